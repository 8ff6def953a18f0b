"""The command-line entry points, ``python -m experiments.<name>``, thin over ``tsjax``.

Importing this package sets glibc's heap for the command before JAX starts its threads
(``tsjax.heap.retain``: one arena that keeps what it frees; ``TSJAX_MALLOC=glibc`` or any of
glibc's own ``MALLOC_*`` variables leaves glibc's settings).
"""

from tsjax import heap as _heap

HEAP_RETAINED = _heap.retain()
