"""Warm numba's disk cache of the compiled loops, in a process of its own.

``python -m app.api.warm [MODEL ...]`` compiles (or loads) the loops of
the models (default :data:`app.sim.fast.WARM_UP_MODELS`) and prints the
seconds per model as JSON; ``--check`` instead loads them from the disk
cache without compiling and prints which are ready. The server runs the
first, then the second, in child processes at start-up (so a compilation of
tens of seconds never holds its event loop or a worker), and only then
routes requests to the compiled loop.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from app.sim.fast.engine import WARM_UP_MODELS, preload, warm_up


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("models", nargs="*", help=f"registered model names (default: {' '.join(WARM_UP_MODELS)})")
    ap.add_argument("--check", action="store_true", help="only load from the disk cache; never compile")
    ap.add_argument("--nice", type=int, default=0, help="lower this process's CPU priority by this much first")
    args = ap.parse_args(argv)
    if args.nice > 0 and hasattr(os, "nice"):
        os.nice(args.nice)  # a background job: the server's requests come first
    models = args.models or None
    out = preload(models) if args.check else warm_up(models)
    print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
