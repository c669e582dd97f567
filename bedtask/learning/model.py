"""Checkpoints of the grasp and success networks, and the loaded model the task uses.

A checkpoint is one ``torch.save`` file that needs nothing else to load: the
extractor's spec and weights, the head's sizes and weights, the network's
input size, the depth preprocessing (:class:`~bedtask.learning.preprocess.Preprocessing`),
the image size the labels refer to, the training configuration, the
train/test split (rollout ids) and the training metrics::

    {"format": "bedtask-picknet/1", "kind": "grasp" | "success", "extractor": {"spec": ..., "state_dict": ...},
     "head": {"kwargs": ..., "state_dict": ...}, "input_size": [w, h], "image_size": [640, 480],
     "preprocessing": {...}, "mirror": bool, "config": {...}, "split": {"train": [...], "test": [...]},
     "metrics": {...}}

``mirror`` (absent before 2026-12-13: false) makes the network average its output with the mirrored
image's (:class:`~bedtask.learning.nets.PickNet`).

:func:`load_model` turns a missing, foreign or incompatible file into a
:class:`~bedtask.errors.ConfigError` that names the file and the problem.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from .preprocess import Preprocessing, preprocess_depth

FORMAT = "bedtask-picknet/1"
MODELS_DIR = Path(__file__).resolve().parent.parent / "models"
#: The shipped default models (trained by `bedtask train` on simulated HSR + Fetch data).
DEFAULT_MODELS = {"grasp": MODELS_DIR / "grasp.pt", "success": MODELS_DIR / "success.pt"}


def save_model(net, path: str | Path, prep: Preprocessing, image_size: tuple[int, int] = (640, 480),
               **record: Any) -> Path:
    """Write ``net`` (a :class:`~bedtask.learning.nets.PickNet`) and everything needed to use it to ``path``."""
    import torch

    if net.inference_copy:
        raise ValueError("an inference copy (PickNet.for_inference) has its BatchNorm folded away and cannot be "
                         "saved; save the network it was made from")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ckpt = {
        "format": FORMAT, "kind": net.kind,
        "extractor": {"spec": net.extractor.spec.to_dict(),
                      "state_dict": {k: v.detach().cpu() for k, v in net.extractor.state_dict().items()}},
        "head": {"kwargs": dict(net.head_kwargs),
                 "state_dict": {k: v.detach().cpu() for k, v in net.head.state_dict().items()}},
        "input_size": list(net.input_size), "image_size": list(image_size), "preprocessing": prep.to_dict(),
        "mirror": bool(net.mirror),
        **record,
    }
    tmp = path.with_name(path.name + ".tmp")
    torch.save(ckpt, tmp)
    tmp.replace(path)
    return path


@contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run the body with ``n`` torch CPU threads, restoring the previous setting afterwards.

    Inference inside a task run uses one thread (the simulator and, often, a second run share the cores;
    with torch's default of one thread per core a forward pass that should take ~15 ms can take 600 ms)."""
    import torch

    previous = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


class LoadedModel:
    """A trained network ready to predict from depth images (see :func:`load_model`)."""

    def __init__(self, net, prep: Preprocessing, image_size: tuple[int, int], ckpt: dict, path: Path) -> None:
        self.net = net.eval()
        self.kind = net.kind
        self.prep = prep
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.record = {k: v for k, v in ckpt.items() if k not in ("extractor", "head")}
        self.path = path
        self._fast = None  # (net.for_inference(), the version of net's weights it was made from)

    def inference_net(self):
        """What the predictions run: :meth:`~bedtask.learning.nets.PickNet.for_inference` of :attr:`net`,
        made on first use and again whenever :attr:`net`'s weights have changed since, with
        :attr:`net`'s current ``mirror``.  :attr:`net` itself stays the trainable, saveable network."""
        # every in-place change of a tensor (an optimiser step, load_state_dict) bumps its _version
        version = tuple(t._version for t in (*self.net.parameters(), *self.net.buffers()))
        if self._fast is None or self._fast[1] != version:
            self._fast = (self.net.for_inference(), version)
        fast = self._fast[0]
        fast.mirror = self.net.mirror
        return fast

    def inputs(self, depths: Sequence[np.ndarray]):
        """Preprocessed network input ``(B, 3, H, W)`` for depth images in metres."""
        from .nets import images_to_tensor

        return images_to_tensor(np.stack([preprocess_depth(d, self.prep) for d in depths]))

    def _forward(self, depths: Sequence[np.ndarray], kind: str, raw: bool = False) -> np.ndarray:
        """The network output for depth images (metres) of the size it was trained on (``raw``: the head's
        undecoded output, e.g. a heatmap head's score map)."""
        import torch

        if self.kind != kind:
            raise ValueError(f"{self.path} is a {self.kind} network, not a {kind} network")
        w, h = self.image_size
        for d in depths:
            shape = np.shape(d)
            if shape != (h, w):
                got = f"{shape[1]}x{shape[0]}" if len(shape) == 2 else f"shape {shape}"
                raise ValueError(f"the {self.kind} network {self.path.name} was trained on {w}x{h} depth images, "
                                 f"got {got}")
        with torch.no_grad():
            x = self.inputs(depths)
            net = self.inference_net()
            out = net.score_map(net.outputs(x)) if raw else net(x)
            return out.numpy().astype(np.float64)

    def predict_points(self, depths: Sequence[np.ndarray]) -> np.ndarray:
        """Grasp network: ``(N, 2)`` pick points ``(u, v)`` in pixels of the depth images."""
        from .nets import from_target

        u, v = from_target(self._forward(depths, "grasp"), *self.image_size)
        return np.stack([np.atleast_1d(u), np.atleast_1d(v)], axis=-1)

    def predict_scores(self, depths: Sequence[np.ndarray]) -> np.ndarray:
        """Heatmap grasp network: ``(N, h, w)`` probabilities over its feature cells (the softmax of the score
        map; cell ``(i, j)`` covers rows ``i·H/h …`` and columns ``j·W/w …`` of the depth image)."""
        if self.net.head_type != "heatmap":
            raise ValueError(f"{self.path.name} has a {self.net.head_type} head: "
                             "no score map (only heatmap grasp networks have one)")
        s = self._forward(depths, "grasp", raw=True)
        p = np.exp(s - s.max(axis=(1, 2), keepdims=True))
        return p / p.sum(axis=(1, 2), keepdims=True)

    def predict_covered(self, depths: Sequence[np.ndarray]) -> np.ndarray:
        """Success network: ``(N,)`` probabilities that the near side is covered enough."""
        return 1.0 / (1.0 + np.exp(-self._forward(depths, "success")[:, 0]))


def load_model(path: str | Path | None = None, kind: str | None = None) -> LoadedModel:
    """Load a checkpoint written by :func:`save_model` (``None``: the shipped default of ``kind``).

    ``kind`` (``"grasp"`` or ``"success"``), when given, must match the file's.
    Raises :class:`~bedtask.errors.ConfigError` naming the file for a missing,
    unreadable, foreign or incompatible checkpoint.
    """
    if path is None:
        if kind not in DEFAULT_MODELS:
            raise ConfigError("load_model(None) needs kind='grasp' or kind='success'")
        path = DEFAULT_MODELS[kind]
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"model checkpoint {path} does not exist"
                          + (" (train one with `bedtask train`)" if path.suffix in (".pt", ".pth") else ""))
    import torch

    from .nets import ExtractorSpec, PickNet, build_extractor

    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unreadable file is the same user error
        raise ConfigError(f"model checkpoint {path} cannot be read as a torch file: "
                          f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        found = ckpt.get("format") if isinstance(ckpt, dict) else type(ckpt).__name__
        raise ConfigError(f"model checkpoint {path} is not a bedtask network (format {found!r}, "
                          f"expected {FORMAT!r})")
    if kind is not None and ckpt.get("kind") != kind:
        raise ConfigError(f"model checkpoint {path} is a {ckpt.get('kind')} network, not a {kind} network")
    try:
        extractor = build_extractor(ExtractorSpec.from_dict(ckpt["extractor"]["spec"]))
        extractor.load_state_dict(ckpt["extractor"]["state_dict"])
        net = PickNet(ckpt["kind"], extractor, ckpt["head"]["kwargs"], input_size=tuple(ckpt["input_size"]),
                      mirror=bool(ckpt.get("mirror", False)))
        net.head.load_state_dict(ckpt["head"]["state_dict"])
        prep = Preprocessing.from_dict(ckpt["preprocessing"])
        image_size = tuple(int(x) for x in ckpt["image_size"])
    except ConfigError as exc:
        raise ConfigError(f"model checkpoint {path}: {exc}") from None
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ConfigError(f"model checkpoint {path} is incompatible with this bedtask: {msg}") from None
    return LoadedModel(net, prep, image_size, ckpt, path)
