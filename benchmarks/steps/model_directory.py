"""Bind a VAE and an MDRNN that lie apart into one model directory (a recipe step).

    python benchmarks/steps/model_directory.py DIR VAE MDRNN

Writes ``DIR/model.json`` naming the two files where they lie (relative to DIR), with their
sha256 and architectures, so that ``--model DIR`` drives them: what a recipe needs where it pairs a
new VAE with a kept MDRNN (``vae_variants.toml``) or a kept pair without its planner file
(``mdrnn_variants.toml``). The two are loaded and checked to fit together first; a file that is
missing or is no checkpoint of its part fails in one line.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from worldplan.models.checkpoint import CheckpointError
from worldplan.models.world_model import MANIFEST, write_manifest


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, metavar="DIR", help="the model directory to write (made if missing)")
    parser.add_argument("vae", type=Path, metavar="VAE", help="the VAE checkpoint")
    parser.add_argument("mdrnn", type=Path, metavar="MDRNN", help="the MDRNN checkpoint")
    args = parser.parse_args()
    for path in (args.vae, args.mdrnn):
        if not path.is_file():
            raise SystemExit(f"{path}: no such file")
    args.folder.mkdir(parents=True, exist_ok=True)
    try:
        manifest = write_manifest(args.folder, args.vae, args.mdrnn)
    except CheckpointError as err:
        raise SystemExit(str(err)) from None
    print(f"wrote {args.folder / MANIFEST}: vae {manifest['parts']['vae']['file']}, "
          f"mdrnn {manifest['parts']['mdrnn']['file']}")


if __name__ == "__main__":
    main()
