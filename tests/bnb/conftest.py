"""Make `import bnb` and the shared helpers work without an installed checkout.

CI installs the project (`pip install -e .`); a plain source tree is not, and pytest's rootdir
insertion puts `tests/` (holding this `bnb/` folder) on sys.path, which would shadow the package.
"""

import sys
from pathlib import Path

_ROOT = Path(__file__).resolve().parents[2]
for _p in (str(Path(__file__).resolve().parent), str(_ROOT)):
    if _p in sys.path:
        sys.path.remove(_p)
    sys.path.insert(0, _p)
