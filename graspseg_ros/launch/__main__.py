"""`python -m graspseg_ros.launch`: the `graspseg-launch` command."""
from __future__ import annotations

import sys

from graspseg_ros.launch.cli import main

sys.exit(main())
