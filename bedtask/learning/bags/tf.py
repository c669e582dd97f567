"""The transform tree of a recording: the camera's pose from a bag's ``/tf`` and ``/tf_static``, as tf2's
buffer gives it (:class:`TfTree`)."""

from __future__ import annotations

import numpy as np

from .images import stamp_of


def frame_name(name: str) -> str:
    """A tf frame's name as the tree keys it."""
    return str(name).lstrip("/")  # ROS 1's tf allowed a leading slash


class TfTree:
    """The transform tree of one recording's ``/tf`` and ``/tf_static`` (``tf2_msgs/TFMessage``): per child
    frame its parent and its transforms in stamp order (a static one holds at every time).  :meth:`lookup`
    gives a frame's pose in another at a time, as tf2's buffer does: each link of the chain interpolated
    between the two messages around the time (rotations by :class:`scipy.spatial.transform.Slerp`), or the
    nearest message where only one is within the tolerance; a link with none that near is no pose."""

    def __init__(self) -> None:
        self.parent: dict[str, str] = {}
        self.static: dict[str, np.ndarray] = {}
        self._samples: dict[str, list[tuple[float, tuple, tuple]]] = {}
        self._sorted: dict[str, tuple] = {}

    def __len__(self) -> int:
        return len(self.parent)

    def add(self, msg, static: bool) -> None:
        """Add the transforms of one ``TFMessage``."""
        for tr in msg.transforms:
            child, parent = frame_name(tr.child_frame_id), frame_name(tr.header.frame_id)
            self.parent[child] = parent
            t, q = tr.transform.translation, tr.transform.rotation
            trans, quat = (t.x, t.y, t.z), (q.x, q.y, q.z, q.w)
            if static:
                self.static[child] = _matrix(np.array(trans), np.array(quat))
            else:
                self._samples.setdefault(child, []).append((stamp_of(tr), trans, quat))
                self._sorted.pop(child, None)

    @property
    def frames(self) -> set[str]:
        return set(self.parent) | set(self.parent.values())

    def chain(self, frame: str) -> list[str]:
        """``frame`` and its ancestors up to the tree's root."""
        out = [frame]
        while out[-1] in self.parent and self.parent[out[-1]] not in out:
            out.append(self.parent[out[-1]])
        return out

    def connected(self, target: str, source: str) -> bool:
        return bool(set(self.chain(target)) & set(self.chain(source)))

    def lookup(self, target: str, source: str, t: float, tol: float) -> tuple[np.ndarray | None, str]:
        """``(T, "")``: the 4x4 pose of frame ``source`` in frame ``target`` at time ``t``; or ``(None, why)``
        when some link has no transform within ``tol`` seconds of ``t``."""
        up_s, up_t = self.chain(source), self.chain(target)
        common = next(f for f in up_s if f in up_t)  # callers check :meth:`connected` first
        to_common = []
        for chain in (up_s, up_t):
            m = np.eye(4)
            for child in chain[: chain.index(common)]:
                link, why = self._link(child, t, tol)
                if link is None:
                    return None, why
                m = link @ m
            to_common.append(m)
        return np.linalg.inv(to_common[1]) @ to_common[0], ""

    def _link(self, child: str, t: float, tol: float) -> tuple[np.ndarray | None, str]:
        """The transform of ``child`` in its parent at ``t`` (see :meth:`lookup`)."""
        if child in self.static:
            return self.static[child], ""
        if child not in self._sorted:
            samples = sorted(self._samples[child], key=lambda x: x[0])
            self._sorted[child] = (np.array([x[0] for x in samples]), np.array([x[1] for x in samples], float),
                                   np.array([x[2] for x in samples], float))
        ts, trans, quats = self._sorted[child]
        j = int(np.searchsorted(ts, t))
        before, after = j - 1 if j > 0 else None, j if j < len(ts) else None
        near = [k for k in (before, after) if k is not None and abs(ts[k] - t) <= tol]
        if not near:
            gap = min(abs(ts[k] - t) for k in (before, after) if k is not None)
            return None, (f"no tf {self.parent[child]} -> {child} within {tol:g} s of its stamp (the nearest is "
                          f"{gap:.3f} s away)")
        if len(near) == 1 or ts[after] == ts[before]:
            k = near[0]
            return _matrix(trans[k], quats[k]), ""
        from scipy.spatial.transform import Rotation, Slerp

        a = (t - ts[before]) / (ts[after] - ts[before])
        rot = Slerp(ts[[before, after]], Rotation.from_quat(quats[[before, after]]))([t])[0]
        m = np.eye(4)
        m[:3, :3] = rot.as_matrix()
        m[:3, 3] = (1 - a) * trans[before] + a * trans[after]
        return m, ""


def _matrix(trans: np.ndarray, quat: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    m = np.eye(4)
    m[:3, :3] = Rotation.from_quat(quat).as_matrix()
    m[:3, 3] = trans
    return m
