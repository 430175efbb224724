"""`graspseg-methods`: the stages, their registered methods and each method's settings with defaults."""
from __future__ import annotations

import argparse
import json
import sys
from typing import Sequence

from graspseg_ros import registry, settings


def text(stages: Sequence[str]) -> str:
    lines = []
    for stage in stages:
        default = registry.default_method(stage)
        lines.append(f"{stage}: {registry.STAGES[stage]}")
        for name, method in registry.methods(stage).items():
            mark = " (default)" if name == default else ""
            lines.append(f"  {stage}.method={name}{mark}: {method.summary}")
            for info in method.settings():
                value = settings.parameter_defaults([info])[info.name]
                choices = f" [{' | '.join(map(str, info.choices))}]" if info.choices else ""
                lines.append(f"      {info.name} = {value!r} ({info.type_name}){choices}: {info.help}")
        lines.append("")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true",
                        help="an object keyed by stage, each mapping method name to its fields")
    parser.add_argument("--stage", action="append", choices=list(registry.STAGES), help="only this stage (repeatable)")
    args = parser.parse_args(argv)
    stages = args.stage or list(registry.STAGES)
    print(json.dumps(registry.describe(stages), indent=2) if args.json else text(stages))
    return 0


if __name__ == "__main__":
    sys.exit(main())
