"""The launcher's public API under the module path `graspseg_ros.launch.launcher` (the names of
`graspseg_ros.launch`), and `python -m graspseg_ros.launch.launcher`, the same as `graspseg-launch`."""
from __future__ import annotations

import sys

import graspseg_ros.launch as _package

__all__ = list(_package.__all__)
globals().update({name: getattr(_package, name) for name in __all__})

if __name__ == "__main__":
    sys.exit(_package.main())
