"""Strip a ``daft-worldmodel fit`` checkpoint to what planning loads (the core's settings and weights), so that a
small model can ship with the repository:

    python -m control.export outputs/wm_control/seed0/step22/last.ckpt control/checkpoints/stacking_daft.ckpt --overwrite
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from data.errors import Parser, UserError, run_command
from data.output import writing
from worldmodel.checkpoint import CORE_CLASS_KEY, CORE_KEY, read_checkpoint


def export(source: Path, target: Path, overwrite: bool = False) -> Path:
    try:
        checkpoint = read_checkpoint(source)
    except (ValueError, FileNotFoundError) as error:
        raise UserError(f"{source}: {error}") from None
    kept = {key: checkpoint[key] for key in (CORE_KEY, CORE_CLASS_KEY, "state_dict") if key in checkpoint}
    with writing(target, inputs=[source], overwrite=overwrite, flag="target") as tmp:
        torch.save(kept, tmp)
    return target


def main(argv: list[str] | None = None) -> int:
    parser = Parser(prog="python -m control.export", description=__doc__,
                    formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("source", type=Path)
    parser.add_argument("target", type=Path)
    parser.add_argument("--overwrite", action="store_true", help="replace an existing target")
    args = parser.parse_args(argv)

    def body() -> None:
        print(f"wrote {export(args.source, args.target, args.overwrite)} ({args.target.stat().st_size / 1e6:.1f} MB)")

    return run_command("export", body)


if __name__ == "__main__":
    sys.exit(main())
