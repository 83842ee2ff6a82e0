"""Pi3 throughput: frames per second and peak memory of one forward pass of the full-size
network (synthetic weights, so no download is needed) on N frames of a given size.

    python bench/pi3_throughput.py --frames 60 --width 504 --height 280 --precision bfloat16

Prints one line per measured pass and a JSON summary. On CUDA the peak is the allocator's
peak device memory; on the CPU it is the process's peak resident set size.
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from forestfuel_core.reconstruction.pi3.inference import predict, select_device  # noqa: E402
from forestfuel_core.reconstruction.pi3.weights import synthetic_pi3  # noqa: E402


def peak_rss_gib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--width", type=int, default=504)
    parser.add_argument("--height", type=int, default=280)
    parser.add_argument("--precision", choices=("bfloat16", "float32"), default="bfloat16")
    parser.add_argument("--device", default="auto")
    parser.add_argument("--repeats", type=int, default=1, help="measured passes after warm-up")
    parser.add_argument("--warmup", type=int, default=0, help="unmeasured passes first")
    args = parser.parse_args()

    device = select_device(args.device)
    started = time.perf_counter()
    model = synthetic_pi3().to(device)
    build_s = time.perf_counter() - started
    frames = np.random.default_rng(0).integers(
        0, 256, (args.frames, args.height, args.width, 3), dtype=np.uint8
    )
    if device.type == "cuda":
        torch.backends.cuda.matmul.allow_tf32 = False
        name = torch.cuda.get_device_name(device)
    else:
        name = f"{platform.processor() or platform.machine()}, {torch.get_num_threads()} threads"
    weights_gib = (
        peak_rss_gib() if device.type == "cpu" else torch.cuda.memory_allocated(device) / 2**30
    )
    for _ in range(args.warmup):
        predict(model, frames, device, args.precision)
    times = []
    for i in range(args.repeats):
        if device.type == "cuda":
            torch.cuda.reset_peak_memory_stats(device)
            torch.cuda.synchronize(device)
        t0 = time.perf_counter()
        predict(model, frames, device, args.precision)
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        times.append(time.perf_counter() - t0)
        print(
            f"pass {i + 1}: {times[-1]:.2f} s, {args.frames / times[-1]:.2f} frames/s", flush=True
        )
    peak = (
        torch.cuda.max_memory_allocated(device) / 2**30 if device.type == "cuda" else peak_rss_gib()
    )
    summary = {
        "device": f"{device.type}: {name}",
        "frames": args.frames,
        "size": f"{args.width}x{args.height}",
        "precision": args.precision,
        "build_and_synthetic_weights_s": round(build_s, 1),
        "forward_s": round(min(times), 2),
        "frames_per_s": round(args.frames / min(times), 3),
        "memory_after_weights_gib": round(weights_gib, 2),
        "peak_memory_gib": round(peak, 2),
        "peak_kind": "cuda max_memory_allocated" if device.type == "cuda" else "process max RSS",
        "torch": torch.__version__,
    }
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
