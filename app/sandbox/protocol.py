"""The channel between the trusted runner and the worker.

Transport
---------
A sealed memfd shared by both processes (it cannot be shrunk or grown, so the
worker cannot make the trusted side's mapping fault), holding::

    offset 0     u32 request sequence number   (written by the trusted side)
    offset 64    u32 response sequence number  (written by the worker)
    offset 128   u32 BOOT_MAGIC once the worker is confined (before any student code)
    offset 192   u32 CPU the worker should run on, + 1; 0 = anywhere (trusted side)
    offset 256   u32 CPU the worker answered from, + 1 (worker; a hint, untrusted)
    offset 4096  request area  (one frame)
    then         response area (one frame)

plus two pipes as doorbells. A side writes its frame into its area, then the
sequence number, then rings the other side's doorbell (always: a write of one
byte costs well under a microsecond when nobody sleeps on it, and it makes
lost wake-ups impossible). The waiting side sleeps on its doorbell until the
sequence number it waits for is there; neither side spins (see ``runner``
for why, and for the CPU words). Ordering relies on x86-64 stores becoming
visible in program order; on other CPUs the runner refuses to use the
shared-memory channel.

The trusted side copies a response out of the shared area before looking at
it, so a worker rewriting the area concurrently can only change its own
answer.

Frames
------
Every frame starts with ``HEADER`` = (body length u32, kind u8, count u8,
name length u16), little-endian. Offsets are from the frame start and float64
data starts on an 8-byte boundary.

``CALL`` (trusted -> worker); count = number of arguments::

    header | layout id u32 | name (utf-8) | ndim of each argument (1 byte each)
           | dims of all arguments (u32 each) | pad to 8 | float64 data

The layout id names (name, shapes); the runner never reuses one, so the
worker decodes the descriptors once per id.

``HELLO`` (trusted -> worker): the body is the submission's source (utf-8).

``RENEW`` (trusted -> worker, no body): a fresh process for the same source.
The worker keeps a parent that never executes the submission: on HELLO it
forks a child that executes the file and answers; on RENEW that child exits
and the parent forks another, which executes the file again and answers the
RENEW with READY (or ERROR), as a new worker would answer HELLO. A child that
exits in any other way takes the parent with it (same status), so the
trusted side sees a crash as before.

``RESULT`` (worker -> trusted); count = ndim::

    header | dims (u32 each) | pad to 8 | float64 data

A CALL whose name is several comma-separated function names is a batch: the
worker calls each with the same arguments, in order, and answers ``RESULTS``
(count = number of answers)::

    header | per answer: ndim u32, MAX_NDIM dims u32 (unused ones 0) | pad to 8
           | float64 data of every answer, one after another

or the ``ERROR`` of the first function that failed, naming it in ``"function"``.

``READY`` and ``ERROR`` (worker -> trusted) carry a small UTF-8 JSON object;
the trusted side parses it with :func:`json.loads` (never :mod:`pickle`),
caps its size and checks every field's type, because the worker is hostile.

``app/sandbox/_worker.py`` repeats these constants (it imports nothing from
the project); a test checks that both copies agree.
"""

from __future__ import annotations

import struct

HEADER = struct.Struct("<IBBH")

# request kinds
REQ_HELLO = 1
REQ_CALL = 2
REQ_RENEW = 3

# response kinds
RESP_READY = 10   # body: JSON {"functions": [names]}
RESP_RESULT = 11
RESP_ERROR = 12   # body: JSON {"kind", "type", "message", "traceback", "line"[, "function"]}
RESP_RESULTS = 13  # the answers of a batch (several functions, one CALL)

# shared-memory layout
OFF_REQ_SEQ = 0
OFF_RESP_SEQ = 64
OFF_BOOT = 128
OFF_CPU = 192
OFF_WCPU = 256
BOOT_MAGIC = 0x5AFEB007
OFF_REQ = 4096

#: Largest number of dimensions of an argument or a result.
MAX_NDIM = 4
#: Modules a worker may be asked to import before its submission arrives (the worker repeats this).
PRELOADABLE = ("lab",)

#: Most functions in one batched CALL.
MAX_BATCH = 16
#: Largest JSON body the trusted side accepts from the worker.
MAX_JSON_BYTES = 256 * 1024


def align8(n: int) -> int:
    """Round ``n`` up to a multiple of 8."""
    return (n + 7) & ~7


def align_page(n: int) -> int:
    """Round ``n`` up to a multiple of 4096."""
    return (n + 4095) & ~4095


def area_sizes(max_source_bytes: int, max_result_values: int) -> tuple[int, int]:
    """(request area, response area) sizes in bytes for the given limits."""
    req = align_page(max(64 * 1024, 8 + max_source_bytes, 1 << 20))
    resp = align_page(max(8 + MAX_JSON_BYTES, 8 + 4 * MAX_NDIM + 8 + 8 * max_result_values))
    return req, resp
