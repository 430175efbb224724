"""``python -m sim_bridge.household``: see :mod:`sim_bridge.household.cli`."""
from __future__ import annotations

from sim_bridge.household.cli import main

raise SystemExit(main())
