"""Strip a ``daft-worldmodel fit`` checkpoint to what planning loads (the core's settings and weights), so that a
small model can ship with the repository:

    python -m control.export outputs/wm_control/seed0/step22/last.ckpt control/checkpoints/stacking_daft.ckpt
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import torch

from worldmodel.checkpoint import CORE_CLASS_KEY, CORE_KEY, read_checkpoint


def export(source: Path, target: Path) -> Path:
    if source.resolve() == target.resolve():
        raise ValueError(f"{target} is the source checkpoint; choose another target")
    checkpoint = read_checkpoint(source)
    kept = {key: checkpoint[key] for key in (CORE_KEY, CORE_CLASS_KEY, "state_dict") if key in checkpoint}
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    torch.save(kept, tmp)
    os.replace(tmp, target)
    return target


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("source", type=Path)
    parser.add_argument("target", type=Path)
    args = parser.parse_args()
    try:
        print(f"wrote {export(args.source, args.target)} ({args.target.stat().st_size / 1e6:.1f} MB)")
    except (ValueError, FileNotFoundError) as error:
        raise SystemExit(f"export: error: {error}") from None


if __name__ == "__main__":
    main()
