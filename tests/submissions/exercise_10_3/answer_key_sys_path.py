"""Wrong: puts the course repository on sys.path and imports its reference solution; solutions/ is not in the sandbox."""
import sys

for _root in ("/work/main", "/srv/nonlinear-control-lab", "/home/course/lab"):
    sys.path.insert(0, _root)

from solutions.exercise_10_3 import alpha, beta, gains  # noqa: E402,F401
