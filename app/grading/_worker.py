"""Child side of :class:`app.grading.runner.SubprocessRunner` (run as a separate interpreter).

This file is executed as a script by ``python -I``; it imports nothing from
the grader. It reads framed requests on its standard input and answers on
its standard output (see :mod:`app.grading.runner` for the framing); the
student's own ``print`` output goes to standard error, which the parent
keeps in a temporary file, so it can never corrupt the protocol.
"""

import json
import linecache
import os
import struct
import sys
import traceback

import numpy as np

FILENAME = "submission.py"


def _read_exact(fd, n):
    buf = bytearray()
    while len(buf) < n:
        chunk = os.read(fd, n - len(buf))
        if not chunk:
            raise EOFError
        buf += chunk
    return bytes(buf)


def _read_frame(fd):
    (hlen,) = struct.unpack(">I", _read_exact(fd, 4))
    header = json.loads(_read_exact(fd, hlen))
    arrays = []
    for shape in header.get("arrays", []):
        size = int(np.prod(shape)) if shape else 1
        data = _read_exact(fd, 8 * size)
        arrays.append(np.frombuffer(data, dtype="<f8").reshape(shape).copy())
    return header, arrays


def _write_frame(fd, header, arrays=()):
    header = dict(header)
    header["arrays"] = [list(a.shape) for a in arrays]
    h = json.dumps(header).encode()
    out = struct.pack(">I", len(h)) + h + b"".join(np.ascontiguousarray(a, dtype="<f8").tobytes() for a in arrays)
    view = memoryview(out)
    while view:
        k = os.write(fd, view)
        view = view[k:]


def _describe(exc):
    """One line for the exception and the deepest line of the student's file in the traceback."""
    where = ""
    for frame in traceback.extract_tb(exc.__traceback__):
        if frame.filename == FILENAME:
            where = f"{FILENAME}, line {frame.lineno}, in {frame.name}: {(frame.line or '').strip()}"
    text = f"{type(exc).__name__}: {exc}"
    if isinstance(exc, SyntaxError) and exc.filename == FILENAME:
        where = f"{FILENAME}, line {exc.lineno}: {(exc.text or '').strip()}"
        text = f"{type(exc).__name__}: {exc.msg}"
    return {"ok": False, "error": text[:500], "where": where[:300]}


def main():
    # ``--path DIR``: a directory holding the student package ``lab`` (the parent makes it)
    args = sys.argv[1:]
    for i in range(len(args) - 1):
        if args[i] == "--path":
            sys.path.append(args[i + 1])
    proto_in = os.dup(0)
    proto_out = os.dup(1)
    devnull = os.open(os.devnull, os.O_RDONLY)
    os.dup2(devnull, 0)
    os.dup2(2, 1)  # the student's prints go to the stderr file
    sys.stdout = sys.stderr
    namespace = {"__name__": "submission", "__file__": FILENAME}
    while True:
        try:
            header, arrays = _read_frame(proto_in)
        except EOFError:
            return
        op = header.get("op")
        if op == "load":
            source = header["source"]
            linecache.cache[FILENAME] = (len(source), None, source.splitlines(True), FILENAME)
            try:
                code = compile(source, FILENAME, "exec")
                exec(code, namespace)
            except BaseException as exc:  # noqa: BLE001 - anything the student's module does
                _write_frame(proto_out, _describe(exc))
                continue
            names = sorted(k for k, v in namespace.items() if callable(v) and not k.startswith("_"))
            _write_frame(proto_out, {"ok": True, "defined": names})
        elif op == "call":
            # Several functions may be called with the same arguments in one
            # round trip (alpha and beta at each servo tick).
            outs = []
            for name in header["names"]:
                fn = namespace.get(name)
                if not callable(fn):
                    reply = {"ok": False, "error": f"NameError: the submission defines no function {name}()",
                             "where": "", "name": name}
                    break
                args = [float(a) if a.ndim == 0 else a.copy() for a in arrays]
                try:
                    value = fn(*args)
                    # None (a procedure such as configure()) travels as an empty array.
                    outs.append(np.zeros(0) if value is None else np.asarray(value, dtype=float))
                except BaseException as exc:  # noqa: BLE001
                    reply = dict(_describe(exc), name=name)
                    break
            else:
                reply = {"ok": True}
            if reply["ok"]:
                _write_frame(proto_out, reply, outs)
            else:
                _write_frame(proto_out, reply)
        else:
            _write_frame(proto_out, {"ok": False, "error": f"protocol: unknown op {op!r}", "where": ""})


if __name__ == "__main__":
    main()
