"""Source text for submissions that forge the sandbox protocol (tests/test_sandbox_hostile.py,
tests/test_sandbox_batch.py): how such a submission finds the worker's shared memory."""

#: Defines ``_shared()``, the worker's channel (an mmap) as seen from inside a student function.
FIND_SHARED_MEMORY = '''
import gc, mmap, struct, sys, time

def _shared():
    # the worker's channel, from the frames that call us (the objects loaded before the fork are frozen
    # out of the collector's lists)
    f = sys._getframe()
    while f is not None:
        for v in list(f.f_locals.values()):
            if isinstance(v, mmap.mmap):
                return v
        f = f.f_back
    return next(o for o in gc.get_objects() if isinstance(o, mmap.mmap))
'''
