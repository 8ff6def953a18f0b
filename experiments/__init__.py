"""The command-line entry points, ``python -m experiments.<name>``, thin over ``tsjax``.

Importing this package as a command starts (``python -m``) first executes the command again
with glibc's heap on transparent huge pages (``tsjax.heap.reexec``; ``TSJAX_HUGE_PAGES=0``
leaves the heap as it is). Imported any other way it does nothing.
"""

from tsjax import heap as _heap

_heap.reexec()
