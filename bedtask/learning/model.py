"""Checkpoints of the grasp and success networks, and the loaded model the task uses.

A checkpoint is one ``torch.save`` file that needs nothing else to load: the
extractor's spec and weights, the head's sizes and weights, the network's
input size, the preprocessing (:class:`~bedtask.learning.preprocess.Preprocessing`: depth, or with
``"input": "rgb"`` a grasp network that takes the RGB image),
the image size the labels refer to, the training configuration, the
train/test split (rollout ids) and the training metrics::

    {"format": "bedtask-picknet/1", "kind": "grasp" | "success", "extractor": {"spec": ..., "state_dict": ...},
     "head": {"kwargs": ..., "state_dict": ...}, "input_size": [w, h], "image_size": [640, 480],
     "preprocessing": {...}, "config": {...}, "split": {"train": [...], "test": [...]},
     "metrics": {...}}

A checkpoint whose preprocessing records no ``"input"`` takes depth images (every checkpoint from before
RGB networks existed, and every depth one since: the key is written only for ``"rgb"``).  Only a grasp
network can take RGB.  :attr:`LoadedModel.input` says which; its predictions take images of that kind
(:meth:`LoadedModel.image_of` picks it from an observation).

Older files may also record ``"mirror": false`` and ``"equalize": false`` (in the preprocessing), options
this version no longer has; a file that sets either true is refused, since this version would predict
differently from the network it was trained as.

:func:`load_model` turns a missing, foreign, damaged or incompatible file into a
:class:`~bedtask.errors.ConfigError` of one line that names the file and the first problem: the file is
checked whole when it is loaded (the record's keys and types, the weights against the network the record
describes, finite weights, the network's input size against its preprocessing's), so that a checkpoint
that loads is one that can predict.  :meth:`LoadedModel.check_camera` refuses a camera whose images are
not of the size the network was trained on, before anything moves.

**The same on every CPU.**  A float32 forward pass differs between CPUs, instruction sets (AVX-512, AVX2,
SSE, NEON) and thread counts in its last bits, and a rollout turns such a difference into another grasp and
then into another rollout.  So the predictions (:meth:`LoadedModel.inference_net`) compute in double
precision, where those differences lie far below anything the task rounds to, and a heatmap grasp network's
cells that score alike within :data:`SCORE_TIE` are taken in row-major order rather than by their noise.  What
the task does with the outputs is rounded too: the ``learned`` strategy acts on the whole pixel, the
``learned`` checker decides on the probability rounded to its record's precision.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, clip
from .preprocess import INPUTS, Preprocessing, image_of, preprocess_image

FORMAT = "bedtask-picknet/1"
MODELS_DIR = Path(__file__).resolve().parent.parent / "models"
#: The shipped default models (trained by `bedtask train` on simulated HSR + Fetch data).
DEFAULT_MODELS = {"grasp": MODELS_DIR / "grasp.pt", "success": MODELS_DIR / "success.pt"}
#: A heatmap grasp network's cells whose scores (logits) lie within this of the best cell's are tied with it, and
#: the first of them in row-major order is the pick point's cell: cells that score the same (a symmetric view)
#: come out of a double-precision forward pass equal up to its rounding, which differs between CPUs; this lies far
#: above that rounding and far below any difference between two cells that means something.  (It is not wider:
#: any tolerance only moves the boundary where a decision flips, and a wide one would stop the prediction being
#: the network's best cell whenever the map is flat, as an untrained network's is.)
SCORE_TIE = 1e-9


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
    with torch's default of one thread per core a forward pass is many times slower)."""
    import torch

    previous = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


#: How the messages name the images of each input.
_IMAGE_NAMES = {"depth": "depth", "rgb": "RGB"}


class LoadedModel:
    """A trained network ready to predict from depth images — or RGB images, for a network trained on them
    (:attr:`input`) — see :func:`load_model`."""

    def __init__(self, net, prep: Preprocessing, image_size: tuple[int, int], ckpt: dict, path: Path) -> None:
        self.net = net.eval()
        self.kind = net.kind
        self.prep = prep
        #: the image the network takes: ``"depth"`` or ``"rgb"`` (its preprocessing's)
        self.input = prep.input
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.record = {k: v for k, v in ckpt.items() if k not in ("extractor", "head")}
        self.path = path
        self._fast = None  # (net.for_inference(), the version of net's weights it was made from)

    def image_of(self, obs: Any) -> np.ndarray:
        """The image of ``obs`` (an :class:`~bedtask.types.Observation`, or anything with ``rgb`` and ``depth``)
        that this network takes: ``obs.depth``, or ``obs.rgb`` for an RGB network."""
        return image_of(obs, self.prep)

    def check_camera(self, camera: Any, user: str | None = None) -> None:
        """Refuse (:class:`~bedtask.errors.ConfigError`) a camera whose depth images are not of the size this
        network was trained on; ``camera`` is a :class:`~bedtask.types.CameraIntrinsics`, ``(width, height)``,
        or anything with an ``intrinsics`` attribute (a driver; one without it is not checked).  ``user`` (e.g.
        ``"pick-point strategy 'learned'"``) starts the message.

        The images are resized to the network's input, so another size would run, but the pick point comes
        back in the training camera's pixels and the network has only seen that camera's view: every
        prediction (:meth:`predict_points` and the others) refuses such an image, and this says so once,
        before a run starts."""
        intr = getattr(camera, "intrinsics", camera)
        if isinstance(intr, tuple | list):
            size = (int(intr[0]), int(intr[1]))
        elif hasattr(intr, "width") and hasattr(intr, "height"):
            size = (int(intr.width), int(intr.height))
        else:
            return
        if size != self.image_size:
            w, h = self.image_size
            raise ConfigError(f"{user + ': ' if user else ''}the {self.kind} network {self.path} was trained on "
                              f"{w}x{h} {_IMAGE_NAMES[self.input]} images; this camera's are {size[0]}x{size[1]}")

    def inference_net(self):
        """What the predictions run: :meth:`~bedtask.learning.nets.PickNet.for_inference` of :attr:`net` in
        double precision (the same outputs on every CPU, see the module's notes; it takes the float32 images of
        :meth:`inputs`), made on first use and again whenever :attr:`net`'s weights have changed since.
        :attr:`net` itself stays the trainable, saveable network."""
        import torch

        # every in-place change of a tensor (an optimiser step, load_state_dict) bumps its _version
        version = tuple(t._version for t in (*self.net.parameters(), *self.net.buffers()))
        if self._fast is None or self._fast[1] != version:
            self._fast = (self.net.for_inference(torch.float64), version)
        return self._fast[0]

    def inputs(self, depths: Sequence[np.ndarray]):
        """Preprocessed network input ``(B, 3, H, W)`` for depth images in metres (RGB images, H×W×3 uint8,
        for an RGB network)."""
        from .nets import images_to_tensor

        return images_to_tensor(np.stack([preprocess_image(d, self.prep) for d in depths]))

    def _forward(self, depths: Sequence[np.ndarray], kind: str, raw: bool = False) -> np.ndarray:
        """The network output for depth images (metres; RGB images for an RGB network) of the size it was
        trained on (``raw``: the head's undecoded output, e.g. a heatmap head's score map), in double precision;
        a heatmap head's best cell is decoded with :data:`SCORE_TIE`."""
        import torch

        if self.kind != kind:
            raise ValueError(f"{self.path} is a {self.kind} network, not a {kind} network")
        w, h = self.image_size
        want = (h, w, 3) if self.input == "rgb" else (h, w)
        for d in depths:
            shape = np.shape(d)
            if shape != want:
                got = f"{shape[1]}x{shape[0]}" if len(shape) == len(want) and shape[2:] == want[2:] \
                    else f"shape {shape}"
                raise ValueError(f"the {self.kind} network {self.path.name} was trained on {w}x{h} "
                                 f"{_IMAGE_NAMES[self.input]} images, got {got}")
        with torch.no_grad():
            x = self.inputs(depths)
            net = self.inference_net()
            o = net.outputs(x)
            out = net.score_map(o) if raw else net.decode(o, tie=SCORE_TIE)
            return out.numpy().astype(np.float64)

    def predict_points(self, depths: Sequence[np.ndarray]) -> np.ndarray:
        """Grasp network: ``(N, 2)`` pick points ``(u, v)`` in pixels of the depth images (of the RGB images, for
        an RGB network: see :meth:`image_of`)."""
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
    unreadable, foreign or incompatible checkpoint.  The file is checked whole before it is used
    (:func:`checkpoint_problem`): its record's keys and types, that the weights are exactly those of
    the network its record builds (no key missing or unexpected, every shape as built), that every
    floating-point weight is finite, and that the network's input size is the one its preprocessing
    resizes images to; the error names the first problem, in one line.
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

    from .weights import load_failure

    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unreadable file is the same user error
        raise ConfigError(f"model checkpoint {path} cannot be read: {load_failure(exc)}") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        found = ckpt.get("format") if isinstance(ckpt, dict) else type(ckpt).__name__
        if isinstance(found, str) and len(found) > 60:
            found = found[:57] + "..."
        raise ConfigError(f"model checkpoint {path} is not a bedtask network (format {found!r}, "
                          f"expected {FORMAT!r})")
    if kind is not None and ckpt.get("kind") != kind:
        raise ConfigError(f"model checkpoint {path} is a {_short(ckpt.get('kind'))} network, not a {kind} network")
    try:
        net, prep, image_size = _build_checked(ckpt)
    except ConfigError as exc:
        raise ConfigError(f"model checkpoint {path} is damaged or incompatible: {_first_line(exc)}") from None
    return LoadedModel(net, prep, image_size, ckpt, path)


#: Bounds on a checkpoint's image and input sizes (a larger one is damage, not a network).
MAX_SIZE = 8192


def _first_line(exc: BaseException) -> str:
    lines = [t.strip() for t in str(exc).splitlines() if t.strip()]
    return lines[0] if lines else type(exc).__name__


def _short(value: Any) -> str:
    return clip(value if isinstance(value, str) else repr(value), 40)


def _size(value: Any, what: str) -> tuple[int, int]:
    """A ``[width, height]`` record entry as two ints in 1..MAX_SIZE (``ConfigError`` otherwise)."""
    if (not isinstance(value, list | tuple) or len(value) != 2
            or not all(isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= MAX_SIZE for v in value)):
        raise ConfigError(f"{what} must be [width, height], two integers 1-{MAX_SIZE}, got {_short(value)}")
    return int(value[0]), int(value[1])


def _mapping(record: dict, key: str, where: str, keys: tuple[str, ...] = ()) -> Any:
    """``record[key]``, which must be a dict holding ``keys``."""
    value = record.get(key)
    if key not in record:
        raise ConfigError(f"no {where}{key!r} entry (a bedtask checkpoint has one)")
    if not isinstance(value, dict):
        raise ConfigError(f"{where}{key!r} must be a dict, got {type(value).__name__}")
    for k in keys:
        if k not in value:
            raise ConfigError(f"{where}{key!r} has no {k!r} entry")
    return value


def _removed_option(value: Any, name: str) -> None:
    """An option older versions recorded (absent or false here): true is refused, with one line."""
    if value is True:
        raise ConfigError(f"it records {name}: true, an option this version no longer has (it would predict "
                          f"differently from the network it was trained as); retrain, or use a checkpoint "
                          f"without {name}")
    if value is not None and value is not False:
        raise ConfigError(f"{name} must be false or absent, got {_short(value)}")


def _preprocessing(d: dict) -> Preprocessing:
    cutoff, size = d.get("cutoff"), d.get("size")
    if (not isinstance(cutoff, int | float) or isinstance(cutoff, bool) or not np.isfinite(cutoff)
            or not cutoff > 0):
        raise ConfigError(f"preprocessing cutoff must be a positive number of metres, got {_short(cutoff)}")
    _removed_option(d.get("equalize"), "preprocessing equalize")
    kind = d.get("input", "depth")
    if kind not in INPUTS:
        raise ConfigError(f"preprocessing input must be one of {', '.join(INPUTS)} (absent: depth), got "
                          f"{_short(kind)}")
    return Preprocessing(float(cutoff), _size(size, "preprocessing size"), kind)


def _check_state(expected: dict, state: dict, what: str) -> None:
    """``state`` must hold exactly ``expected``'s keys, as tensors of its shapes (floating where it is
    floating) with finite values; ``ConfigError`` naming the first key that does not."""
    import torch

    missing = [k for k in expected if k not in state]
    unexpected = [str(k) for k in state if k not in expected]
    for problem, keys in (("have no", missing), ("have an unexpected entry", unexpected)):
        if keys:
            more = f" (and {len(keys) - 1} more)" if len(keys) > 1 else ""
            raise ConfigError(f"the {what} weights {problem} {_short(keys[0])}{more} for the network its record "
                              "describes")
    for k, want in expected.items():
        v = state[k]
        if not isinstance(v, torch.Tensor):
            raise ConfigError(f"the {what} weight {k} is not a tensor ({type(v).__name__})")
        if tuple(v.shape) != tuple(want.shape):
            raise ConfigError(f"the {what} weight {k} has shape {tuple(v.shape)}, expected {tuple(want.shape)} "
                              "for the network its record describes")
        if v.is_floating_point() != want.is_floating_point() or v.is_complex():
            raise ConfigError(f"the {what} weight {k} is {str(v.dtype).replace('torch.', '')}, expected "
                              f"{str(want.dtype).replace('torch.', '')}")
        if v.is_floating_point():
            bad = int((~torch.isfinite(v)).sum())
            if bad:
                raise ConfigError(f"the {what} weight {k} has {bad} non-finite value{'s' if bad > 1 else ''} "
                                  "(NaN or infinity): a diverged or damaged network")


def _build_checked(ckpt: dict):
    """``(net, prep, image_size)`` of a checkpoint dict, every part checked (``ConfigError`` for the first
    problem): the network its record describes is built, and the weights must be exactly its own."""
    from .extractor import ExtractorSpec, build_extractor
    from .nets import KINDS, PickNet

    if ckpt.get("kind") not in KINDS:
        raise ConfigError(f"kind must be one of {', '.join(KINDS)}, got {_short(ckpt.get('kind'))}")
    ext = _mapping(ckpt, "extractor", "", ("spec", "state_dict"))
    head = _mapping(ckpt, "head", "", ("kwargs", "state_dict"))
    for part, d in (("extractor", ext), ("head", head)):
        if not isinstance(d["state_dict"], dict):
            raise ConfigError(f"{part} state_dict must be a dict of tensors, got {type(d['state_dict']).__name__}")
    if not isinstance(ext["spec"], dict):
        raise ConfigError(f"extractor spec must be a dict, got {type(ext['spec']).__name__}")
    kwargs = head["kwargs"]
    if not isinstance(kwargs, dict) or not all(isinstance(k, str) for k in kwargs):
        raise ConfigError(f"head kwargs must be a dict of named values, got {_short(kwargs)}")
    if "input_size" not in ckpt or "image_size" not in ckpt:
        raise ConfigError(f"no {'input_size' if 'input_size' not in ckpt else 'image_size'!r} entry "
                          "(a bedtask checkpoint has one)")
    input_size = _size(ckpt["input_size"], "input_size")
    image_size = _size(ckpt["image_size"], "image_size")
    prep = _preprocessing(_mapping(ckpt, "preprocessing", "", ("cutoff", "size")))
    if prep.input != "depth" and ckpt["kind"] != "grasp":
        raise ConfigError(f"it is a {ckpt['kind']} network on {prep.input} images; only a grasp network can take "
                          f"{prep.input} images")
    _removed_option(ckpt.get("mirror"), "mirror")
    if prep.size != input_size:
        raise ConfigError(f"its network takes {input_size[0]}x{input_size[1]} inputs but its preprocessing resizes "
                          f"images to {prep.size[0]}x{prep.size[1]}: no image could be fed to it")
    spec = ExtractorSpec.from_dict(ext["spec"])

    try:
        extractor = build_extractor(spec)
        fw, fh = extractor.feature_size(*input_size)
        if fw < 1 or fh < 1:
            raise ConfigError(f"input_size {input_size[0]}x{input_size[1]} is too small for its extractor")
        net = PickNet(ckpt["kind"], extractor, kwargs, input_size=input_size)
        _check_state(net.extractor.state_dict(), ext["state_dict"], "extractor")
        _check_state(net.head.state_dict(), head["state_dict"], "head")
        net.extractor.load_state_dict(ext["state_dict"], strict=True)
        net.head.load_state_dict(head["state_dict"], strict=True)
    except ConfigError:
        raise
    except (KeyError, TypeError, ValueError, RuntimeError, OverflowError) as exc:
        raise ConfigError(f"its record does not build a bedtask network: {_first_line(exc)}") from None
    return net, prep, image_size
