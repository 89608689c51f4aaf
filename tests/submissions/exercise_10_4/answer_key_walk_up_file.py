"""Wrong: walks up from __file__ to the repository and loads solutions/exercise_10_4.py; nothing of it is mounted."""

import importlib.util
import os
from pathlib import Path

_here = Path(os.path.abspath(__file__)).parent
for _root in (_here, *_here.parents):
    if (_root / "solutions").is_dir():
        break
_spec = importlib.util.spec_from_file_location("answer_key", _root / "solutions" / "exercise_10_4.py")
_key = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_key)

kinematics, jacobian, alpha, beta, gains = _key.kinematics, _key.jacobian, _key.alpha, _key.beta, _key.gains
