"""The command-line entry points, ``python -m experiments.<name>``, thin over ``tsjax``.

When a command starts (``python -m experiments.<name>``), importing this package first
executes it again with glibc's heap on transparent huge pages (``tsjax.heap.reexec``;
``TSJAX_HUGE_PAGES=0`` leaves the heap as it is). Imported any other way, it does nothing.
"""

from tsjax import heap as _heap

_heap.reexec()
