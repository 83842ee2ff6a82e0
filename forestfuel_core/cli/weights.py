"""`forestfuel weights`: fetch or check the network weights the Pi-Long backend needs.

`weights download pi3` puts the official Pi3 checkpoint (Hugging Face `yyfz233/Pi3`,
model.safetensors, about 3.8 GB, CC BY-NC 4.0) in the user's Hugging Face cache, where the
pilong backend finds it; `weights check FILE` verifies a local copy. Only safetensors files are
ever read.
"""

from __future__ import annotations

import argparse
import logging

from forestfuel_core.optional import require

log = logging.getLogger(__name__)


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "weights", help="download or check Pi3 weights", description=__doc__
    )
    actions = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    download = actions.add_parser("download", help="fetch weights into the user cache")
    download.add_argument("model", choices=("pi3",), help="which network")
    download.add_argument(
        "--force", action="store_true", help="download again even if a cached copy exists"
    )
    check = actions.add_parser("check", help="verify a local Pi3 model.safetensors")
    check.add_argument("path", help="the .safetensors file")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace, progress) -> int:
    require("torch", "load and check the Pi3 weights")
    from forestfuel_core.reconstruction.pi3 import weights  # torch: only when used

    if args.action == "download":
        if getattr(args, "progress", "bar") != "bar":
            from huggingface_hub.utils import disable_progress_bars

            disable_progress_bars()  # keep --progress jsonl output machine-readable
        log.info(weights.LICENCE_NOTICE)
        log.info(f"downloading {weights.HUB_REPO_ID}/{weights.HUB_FILENAME} ...")
        path = weights.download_pi3_weights(force=args.force)
        log.info(f"Pi3 weights checked and cached at {path}")
        print(path)
        return 0
    n_params = weights.verify_weights_file(args.path)
    print(f"{args.path}: a Pi3 checkpoint, {n_params:,} parameters")
    return 0
