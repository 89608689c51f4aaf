"""``python -m bench``: run the speed benchmarks (see bench/run.py)."""

from bench.run import main

if __name__ == "__main__":  # not in the worker processes, which import the main module again
    main()
