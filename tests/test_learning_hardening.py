"""Hardening of checkpoints and datasets: a checkpoint is checked whole when it is loaded; a dataset's writes
are durable and atomic, one process writes it at a time, and it is verified when it is opened
(``bedtask verify`` too).  Small synthetic checkpoints and datasets only."""

from __future__ import annotations

import builtins
import copy
import csv
import io
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch
from learning_data import INTR, POSE, frame, make_dataset, tiny_checkpoint

from bedtask.cli import main
from bedtask.errors import ConfigError
from bedtask.learning.collect import CollectConfig, collect, relabel
from bedtask.learning.dataset import MANIFEST, META, Dataset
from bedtask.learning.dataset_writer import ManifestWriter, make_row, write_images
from bedtask.learning.labels import LABELLER, Label
from bedtask.learning.model import load_model
from bedtask.pickpoints import make_strategy
from bedtask.types import CameraIntrinsics, Observation, Side

pytestmark = pytest.mark.usefixtures("one_torch_thread")


# ----------------------------------------------------------------------------- checkpoints


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory) -> dict:
    """A tiny grasp checkpoint's dict, to damage."""
    path = tiny_checkpoint(tmp_path_factory.mktemp("ckpt") / "grasp.pt")
    return torch.load(path, weights_only=True)


def _damaged(ckpt: dict, tmp_path: Path, change) -> Path:
    c = copy.deepcopy(ckpt)
    change(c)
    path = tmp_path / "damaged.pt"
    torch.save(c, path)
    return path


def _refused(path: Path, match: str, kind: str = "grasp") -> str:
    with pytest.raises(ConfigError) as err:
        load_model(path, kind=kind)
    msg = str(err.value)
    assert "\n" not in msg and str(path) in msg, msg
    assert "Error(s) in loading" not in msg, msg
    assert match in msg, msg
    return msg


def test_nan_weights_are_refused_when_loaded(ckpt, tmp_path):
    path = _damaged(ckpt, tmp_path, lambda c: c["head"]["state_dict"]["out.bias"].fill_(float("nan")))
    _refused(path, "the head weight out.bias has 2 non-finite values")
    inf = _damaged(ckpt, tmp_path,
                   lambda c: c["extractor"]["state_dict"]["bn1.running_var"].__setitem__(0, float("inf")))
    _refused(inf, "the extractor weight bn1.running_var has 1 non-finite value ")


@pytest.mark.parametrize("change, match", [
    (lambda c: c["head"]["state_dict"].pop("out.bias"), "the head weights have no out.bias"),
    (lambda c: c["head"]["state_dict"].__setitem__("extra.weight", torch.zeros(1)),
     "the head weights have an unexpected entry extra.weight"),
    (lambda c: c["head"]["state_dict"].__setitem__("out.bias", torch.zeros(3)),
     "the head weight out.bias has shape (3,), expected (2,)"),
    (lambda c: c["extractor"]["state_dict"].pop("conv1.weight"), "the extractor weights have no conv1.weight"),
    (lambda c: c["extractor"]["state_dict"].__setitem__("conv1.weight", torch.zeros(8, 1, 5, 5)),
     "conv1.weight has shape (8, 1, 5, 5), expected (8, 3, 5, 5)"),  # a one-channel (depth-only) stem
    (lambda c: c["head"]["state_dict"].__setitem__("out.bias", 3), "out.bias is not a tensor (int)"),
    (lambda c: c["head"]["state_dict"].__setitem__("out.bias", torch.zeros(2, dtype=torch.int64)),
     "out.bias is int64, expected float32"),
    (lambda c: c.__setitem__("head", "weights"), "'head' must be a dict, got str"),
    (lambda c: c.pop("preprocessing"), "no 'preprocessing' entry"),
    (lambda c: c["head"].__setitem__("kwargs", [1, 2]), "head kwargs must be a dict"),
    (lambda c: c.__setitem__("image_size", [-640, 480]), "image_size must be [width, height]"),
    (lambda c: c.__setitem__("mirror", "no"), "mirror must be false or absent, got no"),
    (lambda c: c.__setitem__("mirror", True), "it records mirror: true, an option this version no longer has"),
    (lambda c: c["preprocessing"].__setitem__("equalize", True), "records preprocessing equalize: true"),
    (lambda c: c["preprocessing"].__setitem__("cutoff", float("nan")), "preprocessing cutoff must be a positive"),
])
def test_a_checkpoint_of_the_wrong_structure_is_one_line_naming_the_first_problem(ckpt, tmp_path, change, match):
    _refused(_damaged(ckpt, tmp_path, change), match)


def test_a_network_input_its_preprocessing_does_not_make_is_refused(ckpt, tmp_path):
    # the images are resized to the preprocessing's size; a network built for another input size would refuse
    # every image (and a checkpoint whose head depends on the size would not even load its weights)
    path = _damaged(ckpt, tmp_path, lambda c: c["preprocessing"].__setitem__("size", [160, 160]))
    _refused(path, "its network takes 224x224 inputs but its preprocessing resizes images to 160x160")


def test_garbage_files_are_one_line(tmp_path):
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(tiny_checkpoint(tmp_path / "whole.pt").read_bytes()[:2000])
    _refused(truncated, "cannot be read")
    lst = tmp_path / "list.pt"
    torch.save([1, 2, 3], lst)
    _refused(lst, "is not a bedtask network (format 'list'")
    pickled = tmp_path / "pickled.pt"
    torch.save({"format": "bedtask-picknet/1", "x": Path("a")}, pickled)  # an object weights-only loading refuses
    _refused(pickled, "weights-only loading refuses")


def test_the_learned_strategy_refuses_a_camera_of_another_size_before_anything_moves(tmp_path):
    model = tiny_checkpoint(tmp_path / "grasp.pt")
    s = make_strategy("learned", {"model": str(model)})

    class Driver:  # what the run has before the first rollout: the driver and its camera
        intrinsics = CameraIntrinsics.from_fovy(320, 240, 45.0)

    with pytest.raises(ConfigError, match=r"pick-point strategy 'learned': the grasp network .*grasp\.pt was "
                                          r"trained on 640x480 depth images; this camera's are 320x240"):
        s.check_camera(Driver())
    s.check_camera(CameraIntrinsics.from_fovy(640, 480, 45.0))  # the camera it was trained on
    s.check_camera((640, 480))
    s.check_camera(object())  # a driver that does not say is not checked

    from bedtask.checkers import make_checker

    checker = make_checker("learned", model=str(tiny_checkpoint(tmp_path / "success.pt", "success", (0.0,))))
    with pytest.raises(ConfigError, match="coverage checker 'learned': the success network .* 320x240"):
        checker.check_camera(Driver())


# ----------------------------------------------------------------------------- datasets


def _fd_path(fd: int) -> str:
    return os.readlink(f"/proc/self/fd/{fd}")


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="needs /proc to name fsynced files")
def test_images_and_their_folder_are_fsynced_before_their_manifest_row(tmp_path, monkeypatch):
    rgb, depth = frame(300, 250, 0.7, np.random.default_rng(0))
    obs = Observation(rgb=rgb, depth=depth, intrinsics=INTR, camera_pose=POSE, robot="hsr", side=Side.BOTTOM,
                      timestamp=0.0)
    row = make_row(robot="hsr", blanket="white", seed=0, rollout="hsr-00000", pull=0, obs=obs,
                   label=Label(True, 300, 250), truth_uv=(300, 250), truth_visible=True, side_coverage=0.7,
                   coverage=0.7, threshold=0.9)
    synced: list[str] = []
    real = os.fsync

    def fsync(fd):
        synced.append(_fd_path(fd))
        real(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    tmp_path = Path(os.path.realpath(tmp_path))
    with ManifestWriter(tmp_path) as w:
        synced.clear()
        write_images(tmp_path, row, rgb, depth)
        w.append(row)
    manifest = synced.index(str(tmp_path / MANIFEST))
    before = synced[:manifest]
    folder = str(tmp_path / "images" / "hsr")
    assert folder in before, synced  # the folder holding the new names
    for key in ("rgb", "depth"):  # each image's data (under its temporary name, before the rename)
        stem = Path(row[key]).stem
        assert any(Path(p).parent == Path(folder) and Path(p).name.startswith(stem) for p in before), synced
    assert str(tmp_path / "images") in before  # the new robot folder's own name


class _Killed(BaseException):
    """A simulated kill: nothing catches it."""


def _killing_writes_to(monkeypatch, name: str) -> None:
    """Make every text write to a file whose name contains ``name`` write half its data, then die."""
    real_open = io.open

    class Torn:
        def __init__(self, f):
            self._f = f

        def write(self, data):
            self._f.write(data[: len(data) // 2])
            self._f.flush()
            raise _Killed

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self._f.close()

        def __getattr__(self, attr):
            return getattr(self._f, attr)

    def fake_open(file, mode="r", *args, **kwargs):
        f = real_open(file, mode, *args, **kwargs)
        if "w" in mode and name in os.fspath(file):
            return Torn(f)
        return f

    monkeypatch.setattr(io, "open", fake_open)
    monkeypatch.setattr(builtins, "open", fake_open)


def _collected(root: Path) -> tuple[CollectConfig, dict]:
    """A 4-sample dataset with the meta.json `bedtask collect` would have written, and the config that
    continues it without anything left to collect (so no simulator is started)."""
    make_dataset(root, rollouts=2, frames=2, robots=("hsr",))
    cfg = CollectConfig(robots=("hsr",), per_robot=4, pulls=1)
    meta = {"config": cfg.to_dict(), "command": "first", "format": "bedtask-dataset/1", "labeller": dict(LABELLER)}
    (root / META).write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    return cfg, meta


def test_a_kill_while_meta_json_is_written_leaves_it_whole(tmp_path, monkeypatch):
    cfg, meta = _collected(tmp_path)
    with monkeypatch.context() as m:
        _killing_writes_to(m, META)
        with pytest.raises(_Killed):
            collect(tmp_path, cfg, quiet=True, command="second")
    assert Dataset.open(tmp_path).meta == meta  # the old one, whole: collect, train and evaluate still open it
    assert collect(tmp_path, cfg, quiet=True, command="second")["samples"] == 4
    assert Dataset.open(tmp_path).meta["command"] == "second"


def test_meta_json_is_only_written_when_it_changes(tmp_path):
    cfg, _ = _collected(tmp_path)
    collect(tmp_path, cfg, quiet=True, command="same")
    os.utime(tmp_path / META, ns=(1_000_000_000, 1_000_000_000))
    collect(tmp_path, cfg, quiet=True, command="same")
    assert (tmp_path / META).stat().st_mtime_ns == 1_000_000_000


def test_a_second_writer_is_refused_with_the_first_ones_pid(tmp_path):
    """A real second process holds the dataset's writer (as `bedtask collect` does); a collector, a
    relabel and another writer here are all refused, in one line naming it; once it is gone, they are not."""
    make_dataset(tmp_path, rollouts=2, frames=2, robots=("hsr",))
    code = textwrap.dedent(f"""
        import sys
        from bedtask.learning.dataset_writer import ManifestWriter
        with ManifestWriter({str(tmp_path)!r}):
            print("writing", flush=True)
            sys.stdin.readline()
    """)
    child = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "writing"
        refused = f"dataset {tmp_path} is being written by another process (pid {child.pid})"
        with pytest.raises(ConfigError, match=refused.replace("(", r"\(").replace(")", r"\)")):
            ManifestWriter(tmp_path)
        with pytest.raises(ConfigError, match="is being written by another process"):
            relabel(tmp_path)
        with pytest.raises(ConfigError, match="is being written by another process"):
            collect(tmp_path, CollectConfig(robots=("hsr",), per_robot=4, pulls=1), quiet=True)
        assert main(["relabel", str(tmp_path)]) == 2
        assert len(Dataset.open(tmp_path)) == 4  # reading is never refused
    finally:
        child.communicate("\n", timeout=60)
    assert child.returncode == 0
    ManifestWriter(tmp_path).close()  # the lock went with it
    assert relabel(tmp_path)["frames"] == 4


def _append_row(root: Path, row: list[str]) -> None:
    with open(root / MANIFEST, "a", newline="", encoding="utf-8") as f:
        csv.writer(f, lineterminator="\n").writerow(row)


def _rows(root: Path) -> list[list[str]]:
    with open(root / MANIFEST, newline="", encoding="utf-8") as f:
        return list(csv.reader(f))[1:]


def test_opening_a_dataset_with_missing_images_is_refused(tmp_path):
    make_dataset(tmp_path, rollouts=2, frames=2, robots=("hsr",))
    (tmp_path / "images/hsr/hsr-00001_p00_depth.png").unlink()
    (tmp_path / "images/hsr/hsr-00001_p01_rgb.png").unlink()
    with pytest.raises(ConfigError) as err:
        Dataset.open(tmp_path)
    msg = str(err.value)
    assert "\n" not in msg
    assert "line 4 (hsr-00001_p00): its depth image images/hsr/hsr-00001_p00_depth.png is missing" in msg
    assert "(and 1 more problem)" in msg and f"`bedtask verify {tmp_path}`" in msg


def test_opening_a_dataset_with_a_duplicate_sample_id_is_refused(tmp_path):
    make_dataset(tmp_path, rollouts=2, frames=2, robots=("hsr",))
    _append_row(tmp_path, _rows(tmp_path)[1])  # two writers at once write the same sample twice
    with pytest.raises(ConfigError, match=r"line 6: sample hsr-00000_p01 again \(first on line 3\)"):
        Dataset.open(tmp_path)


def test_a_torn_last_line_is_still_left_out(tmp_path):
    make_dataset(tmp_path, rollouts=2, frames=2, robots=("hsr",))
    with open(tmp_path / MANIFEST, "a") as f:
        f.write("hsr-00009_p00,hsr,wh")
    assert len(Dataset.open(tmp_path)) == 4


def test_verify(tmp_path, capsys):
    make_dataset(tmp_path, rollouts=2, frames=2, robots=("hsr",))
    assert main(["verify", str(tmp_path)]) == 0
    assert capsys.readouterr().out == f"{tmp_path}: ok (4 samples, images present)\n"
    assert main(["verify", str(tmp_path), "--deep"]) == 0
    assert "images decoded and sized" in capsys.readouterr().out

    rows = _rows(tmp_path)
    (tmp_path / "images/hsr/hsr-00001_p00_depth.png").unlink()
    _append_row(tmp_path, rows[1])
    bad = list(rows[0])
    bad[0], bad[5] = "hsr-00001_p07", "seven"  # a new id, and a pull that is not a number
    _append_row(tmp_path, bad)
    (tmp_path / "images/hsr/hsr-00001_p01_rgb.png").write_bytes(b"\x89PNG not really")
    with open(tmp_path / MANIFEST, "a") as f:
        f.write("hsr-00009_p00,hsr,wh")  # torn
    (tmp_path / META).write_text('{"config": {"pul')
    assert main(["verify", str(tmp_path)]) == 2
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith(f"{tmp_path}: note: the manifest's last line is torn")
    assert f"{tmp_path}: line 4 (hsr-00001_p00): its depth image images/hsr/hsr-00001_p00_depth.png is missing" in out
    assert f"{tmp_path}: line 6: sample hsr-00000_p01 again (first on line 3)" in out
    assert f"{tmp_path}: line 7 (hsr-00001_p07): pull is not an integer ('seven')" in out
    assert any(line.startswith(f"{tmp_path}: {tmp_path / META} cannot be read as JSON") for line in out)
    assert out[-1] == f"{tmp_path}: 4 problems (6 samples)"
    assert not any("cannot be decoded" in line for line in out)  # only with --deep

    assert main(["verify", str(tmp_path), "--deep", "--max-lines", "2"]) == 2
    out = capsys.readouterr().out.splitlines()
    assert out[-2:] == [f"{tmp_path}: ... and 3 more", f"{tmp_path}: 5 problems (6 samples)"]
    assert main(["verify", str(tmp_path), "--deep"]) == 2
    assert any("line 5 (hsr-00001_p01): its rgb image images/hsr/hsr-00001_p01_rgb.png cannot be decoded" in line
               for line in capsys.readouterr().out.splitlines())

    assert main(["verify", str(tmp_path / "none")]) == 2
    assert capsys.readouterr().out.splitlines()[0] == f"{tmp_path / 'none'}: no such folder"
    (tmp_path / "plain").write_text("x")
    assert main(["verify", str(tmp_path / "plain")]) == 2
    assert "not a folder" in capsys.readouterr().out
    (tmp_path / "empty").mkdir()
    assert main(["verify", str(tmp_path / "empty")]) == 2
    assert capsys.readouterr().out.splitlines()[0] == f"{tmp_path / 'empty'}: no manifest.csv (not a dataset " \
        "folder; make one with `bedtask collect`)"  # the folder named once, not twice


def test_verify_finds_an_empty_image_without_deep(tmp_path, capsys):
    make_dataset(tmp_path, rollouts=1, frames=2, robots=("hsr",))
    first = next(iter(sorted((tmp_path / "images" / "hsr").glob("*_depth.png"))))
    first.write_bytes(b"")
    assert main(["verify", str(tmp_path)]) == 2
    assert f"its depth image images/hsr/{first.name} is an empty file" in capsys.readouterr().out


def test_a_run_refuses_a_camera_the_shipped_networks_were_not_trained_on_before_anything_moves(tmp_path):
    from bedtask.run import resolve, run_task
    from bedtask.trees import load
    from bedtask_drivers.stub import StubDriver

    task = load(Path(__file__).resolve().parent.parent / "trees" / "bed_making_learned.yaml")
    spec = resolve(task)
    spec.driver, spec.out, spec.rollouts = "stub", str(tmp_path / "out"), 1
    driver = StubDriver(image_size=(320, 240))
    with pytest.raises(ConfigError, match="trained on 640x480 depth images; this camera's are 320x240"):
        run_task(task, spec, driver=driver)
    assert driver.calls == [] and not (tmp_path / "out" / "results.jsonl").exists()
