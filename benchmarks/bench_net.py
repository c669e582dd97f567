"""Forward-pass time of the grasp network on one CPU core.

Prints, for the shipped extractor (``bedtask/models/extractor.pt``) or ``--weights``:
the grasp network's forward at batch 1 (median and p90 over ``--runs`` runs after
warm-up) as bedtask's predictions run it (``PickNet.for_inference(torch.float64)``: BatchNorm folded, in
double precision, so that every CPU gives the same pick points), beside the float32 inference copy
(channels-last) and the trainable network itself, the extractor and the head alone at batch 1, the per-image feature
extraction at batch 32 and 8 (as training caches features), and parameter counts.  ``--resnet18 D``
also times a ResNet-18 truncated after layer D (random weights: timing only).

The head is the shipped grasp network's (``bedtask/models/grasp.pt``) unless ``--head`` names one of
``bedtask train``'s (``heatmap``, ``regression``).

    .venv/bin/python benchmarks/bench_net.py [--runs 200] [--head heatmap] [--resnet18 3]
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np
import torch

from bedtask.learning.extractor import ExtractorSpec, FeatureExtractor, build_extractor, load_extractor
from bedtask.learning.nets import INPUT_SIZE, PickNet
from bedtask.learning.train import GRASP_HEADS


def _interleaved(fns: dict, x: torch.Tensor, runs: int, warmup: int) -> dict[str, np.ndarray]:
    """Milliseconds of each of ``runs`` calls of each function on ``x``, after ``warmup``; the functions run in
    turn (one call of each per round), so that a machine whose speed drifts (a shared host) slows them all
    alike and their ratios hold."""
    with torch.inference_mode():
        for _ in range(warmup):
            for fn in fns.values():
                fn(x)
        out = {k: np.empty(runs) for k in fns}
        for i in range(runs):
            for k, fn in fns.items():
                t = time.perf_counter()
                fn(x)
                out[k][i] = time.perf_counter() - t
    return {k: v * 1e3 for k, v in out.items()}


def _times(fn, x: torch.Tensor, runs: int, warmup: int) -> np.ndarray:
    """Milliseconds of each of ``runs`` calls of ``fn`` on ``x``, after ``warmup``."""
    return _interleaved({"fn": fn}, x, runs, warmup)["fn"]


def _count(m: torch.nn.Module) -> int:
    return sum(p.numel() for p in m.parameters())


def bench(name: str, extractor: FeatureExtractor, runs: int, batch_runs: int, head: dict) -> None:
    """Print the figures for one extractor with the grasp head ``head`` (its keyword arguments)."""
    net = PickNet("grasp", extractor, head).eval()
    fast = net.for_inference(torch.float64)  # what bedtask's predictions run (LoadedModel.inference_net)
    fast32 = net.for_inference()
    w, h = INPUT_SIZE
    x1 = torch.rand(1, 3, h, w) * 255
    x32 = torch.rand(32, 3, h, w) * 255
    t = _interleaved({"fast": fast, "fast32": fast32, "eager": net}, x1, runs, 20)
    t_net, t_32, t_eager = t["fast"], t["fast32"], t["eager"]
    x1d = x1.to(torch.float64)
    t_ext = _times(fast.extractor, x1d, runs, 20)
    with torch.inference_mode():
        feats = fast.extractor(x1d)
    t_head = _times(fast.head, feats, runs, 20)
    t_b8 = _times(extractor, x32[:8], batch_runs * 4, 2) / 8
    t_b32 = _times(extractor, x32, batch_runs, 2) / 32
    fw, fh = extractor.feature_size(w, h)
    print(f"\n{name}: {extractor.spec.arch}, widths {extractor.spec.widths}, blocks {extractor.spec.blocks}, "
          f"stride {extractor.stride} -> features {extractor.out_channels}x{fh}x{fw}")
    print(f"  head: {net.head_type} {head}")
    print(f"  parameters: extractor {_count(extractor):,}  head {_count(net.head):,}  total {_count(net):,}")
    def line(label: str, t: np.ndarray, extra: str = "") -> None:
        print(f"  {label:<32} median {np.median(t):6.2f} ms   p90 {np.percentile(t, 90):6.2f} ms{extra}")

    line("grasp network forward, batch 1:", t_net,
         f"   ({runs} runs; the double-precision inference copy, as bedtask runs it)")
    line("  the float32 inference copy:", t_32, f"   (channels-last; median ratio {np.median(t_net / t_32):.2f})")
    line("  the trainable network itself:", t_eager,
         f"   (BatchNorm unfolded, NCHW; median ratio {np.median(t_net / t_eager):.2f})")
    line("extractor alone, batch 1:", t_ext, "   (double precision)")
    line("head alone, batch 1:", t_head, "   (double precision)")
    for label, t, n in (("batch 32", t_b32, batch_runs), ("batch 8", t_b8, batch_runs * 4)):
        print(f"  {'feature extraction, ' + label + ':':<32} median {np.median(t):6.2f} ms/image   ({n} batches)")


def main(argv: list[str] | None = None) -> int:
    """Command line."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--weights", default=None, help="extractor file (default: the shipped one)")
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--batch-runs", type=int, default=10)
    ap.add_argument("--head", choices=sorted(GRASP_HEADS), default=None,
                    help="time this head of `bedtask train` (default: the shipped grasp network's)")
    ap.add_argument("--resnet18", type=int, default=None, metavar="D", help="also time ResNet-18 up to layer D")
    args = ap.parse_args(argv)
    if args.head:
        head = dict(GRASP_HEADS[args.head])
    else:
        from bedtask.learning.model import load_model

        shipped = load_model(kind="grasp").net
        head = dict(shipped.head_kwargs)
    torch.set_num_threads(1)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} thread, python {platform.python_version()}, "
          f"input {INPUT_SIZE[0]}x{INPUT_SIZE[1]}")
    bench("shipped extractor" if args.weights is None else args.weights, load_extractor(args.weights), args.runs,
          args.batch_runs, head)
    if args.resnet18:
        bench(f"ResNet-18 to layer{args.resnet18} (random weights)",
              build_extractor(ExtractorSpec.resnet18(args.resnet18)), max(20, args.runs // 4), 3, head)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
