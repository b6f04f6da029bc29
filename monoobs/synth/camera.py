"""Pinhole camera, poses, and the camera's walk through a scene.

The paper's camera sat on a wobbly lab chair pushed along a corridor at 25 fps: the walk here
moves forward along a loop (a rounded rectangle: a corridor's lane with U-turns at the ends, or a
lap of a room with 90-degree turns), slows in the turns, glances aside now and then, and wobbles:
a few slow sinusoids in roll, pitch, yaw and height plus occasional jolts (a damped shake, as when
a chair wheel hits a seam).  Every random stream is its own ``PCG64`` generator drawn in time
order, so the first ``n`` poses of a longer walk equal the poses of a shorter one.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from monoobs.synth.scene import PathSpec, Scene

#: default horizontal field of view, degrees (a laptop/webcam lens)
HFOV_DEG = 65.0


@dataclass(frozen=True)
class Pose:
    """Camera position ``(x, y, z)`` in metres and orientation in radians.

    ``yaw`` turns right (towards ``+x``) from looking along ``+z``; ``pitch`` looks up; ``roll``
    turns the camera clockwise as seen from behind it.
    """

    position: tuple[float, float, float]
    yaw: float = 0.0
    pitch: float = 0.0
    roll: float = 0.0

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World directions of the image's right, down and the optical axis (orthonormal)."""
        cy, sy = math.cos(self.yaw), math.sin(self.yaw)
        cp, sp = math.cos(self.pitch), math.sin(self.pitch)
        cr, sr = math.cos(self.roll), math.sin(self.roll)
        fw0 = np.array([sy, 0.0, cy])
        right0 = np.array([cy, 0.0, -sy])
        up0 = np.array([0.0, 1.0, 0.0])
        fw = fw0 * cp + up0 * sp
        up1 = up0 * cp - fw0 * sp
        right = right0 * cr - up1 * sr
        up = up1 * cr + right0 * sr
        return right, -up, fw

    def to_dict(self) -> dict[str, float | list[float]]:
        return {"position": [round(float(v), 6) for v in self.position], "yaw": round(self.yaw, 6),
                "pitch": round(self.pitch, 6), "roll": round(self.roll, 6)}


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics for a ``width`` x ``height`` image: focal ``f`` (px), centre ``cx, cy``.

    Pixel ``(row, col)`` is sampled at its centre, ``(col + 0.5, row + 0.5)``.
    """

    width: int
    height: int
    f: float
    cx: float
    cy: float

    @classmethod
    def from_fov(cls, size: tuple[int, int], hfov_deg: float = HFOV_DEG) -> Intrinsics:
        w, h = int(size[0]), int(size[1])
        f = (w / 2) / math.tan(math.radians(hfov_deg) / 2)
        return cls(w, h, f, w / 2, h / 2)

    def project(self, pose: Pose, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates ``(N, 2)`` (col, row) and camera depths ``(N,)`` of world points."""
        right, down, fw = pose.basis()
        q = np.asarray(points, np.float64) - np.asarray(pose.position, np.float64)
        z = q @ fw
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.stack([self.cx + self.f * (q @ right) / z, self.cy + self.f * (q @ down) / z], -1)
        return uv, z


# -- the loop ---------------------------------------------------------------------------------
def _loop_geometry(spec: PathSpec) -> tuple[float, float, float]:
    r = spec.radius
    lz = max(spec.z1 - spec.z0 - 2 * r, 0.0)
    lx = max(spec.x1 - spec.x0 - 2 * r, 0.0)
    return lz, lx, r


def loop_length(spec: PathSpec) -> float:
    """Perimeter of the loop, metres."""
    lz, lx, r = _loop_geometry(spec)
    return 2 * (lz + lx) + 2 * math.pi * r


def loop_point(spec: PathSpec, s: float) -> tuple[float, float, float, bool]:
    """Position ``(x, z)``, heading yaw and whether in a turn, at arc length ``s`` on the loop.

    The loop starts at the beginning of the left straight heading ``+z`` and turns right at each
    corner; ``clockwise=False`` mirrors it in ``x`` (left turns).
    """
    lz, lx, r = _loop_geometry(spec)
    per = loop_length(spec)
    s = s % per
    x, z = spec.x0, spec.z0 + r
    legs = (lz, lx, lz, lx)
    yaw = 0.0
    on_arc = False
    for k in range(4):
        psi = k * math.pi / 2
        fx, fz = math.sin(psi), math.cos(psi)
        rx, rz = math.cos(psi), -math.sin(psi)
        if s <= legs[k]:
            x, z, yaw = x + fx * s, z + fz * s, psi
            break
        s -= legs[k]
        x, z = x + fx * legs[k], z + fz * legs[k]
        arc = math.pi / 2 * r
        ccx, ccz = x + r * rx, z + r * rz
        if s <= arc or k == 3:
            a = min(s / r if r > 0 else 0.0, math.pi / 2)
            ang = psi + a
            x, z, yaw = ccx - r * math.cos(ang), ccz + r * math.sin(ang), ang
            on_arc = True
            break
        s -= arc
        ang = psi + math.pi / 2
        x, z = ccx - r * math.cos(ang), ccz + r * math.sin(ang)
    if not spec.clockwise:
        x, yaw = spec.x0 + spec.x1 - x, -yaw
    return x, z, yaw, on_arc


def _events(rng: np.random.Generator, horizon: float, mean_gap: float) -> list[tuple[float, np.ndarray]]:
    """Event times (Poisson, drawn in time order) with 4 uniform random numbers each."""
    out: list[tuple[float, np.ndarray]] = []
    t = float(rng.exponential(mean_gap))
    while t < horizon:
        out.append((t, rng.random(4)))
        t += float(rng.exponential(mean_gap))
    return out


def _smoothstep(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return x * x * (3 - 2 * x)


def camera_path(scene: Scene, n_frames: int, fps: float = 25.0, seed: int = 0, *,
                start: int = 0, pitch_deg: float | None = None) -> list[Pose]:
    """Poses for frames ``start .. start + n_frames - 1`` of the walk (``start >= -1``).

    Frame ``-1`` is one step before the first frame (the ``prev/`` image of frame 0).

    Parameters
    ----------
    scene : Scene
        Its ``path`` gives the loop, the walking speed and the camera height.
    n_frames : int
    fps : float
        Frames per second (the paper's videos: 25).
    seed : int
        Seeds the wobble, the glances and the jolts (not the scene).
    start : int
        The first frame (-1: one step before frame 0).
    pitch_deg : float, optional
        The walk's fixed pitch in degrees (default: drawn from the seed, -5..+2), to which the
        wobble and the jolts add.

    Returns
    -------
    list of Pose
    """
    if n_frames < 0:
        raise ValueError(f"n_frames must be >= 0, got {n_frames}")
    if start < -1:
        raise ValueError(f"start must be >= -1, got {start}")
    if fps <= 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    spec = scene.path
    assert spec is not None
    dt = 1.0 / fps
    last = start + n_frames  # frames [-1, last)
    horizon = (last + 1) * dt + 1.0

    def stream(k: int) -> np.random.Generator:
        return np.random.Generator(np.random.PCG64([int(seed), 1000 + k]))

    base = stream(0)
    per = loop_length(spec)
    lz, _, _ = _loop_geometry(spec)
    s0 = float(base.random()) * 0.3 * lz
    pitch0 = math.radians(-5.0 + 7.0 * float(base.random()))
    if pitch_deg is not None:
        pitch0 = math.radians(float(pitch_deg))
    speed_f, speed_p = 0.05 + 0.1 * float(base.random()), float(base.random()) * 2 * math.pi
    # wobble: three sinusoids per channel (roll, pitch, yaw, height, sway)
    amps = (math.radians(1.4), math.radians(1.0), math.radians(0.8), 0.012, 0.02)
    waves = []
    for amp in amps:
        f = 0.25 + 2.2 * base.random(3)
        ph = base.random(3) * 2 * math.pi
        a = amp * (0.5 + base.random(3)) / 1.5
        waves.append((f, ph, a))
    glances = _events(stream(1), horizon, 6.0)
    jolts = _events(stream(2), horizon, 4.0)
    glance_t = [e[0] for e in glances]
    jolt_t = [e[0] for e in jolts]

    # Python's math (not numpy's vectorised sin) keeps poses identical across CPUs
    waves_py = [[(float(fi), float(pi), float(ai)) for fi, pi, ai in zip(f, ph, a, strict=True)]
                for f, ph, a in waves]

    def wobble(t: float) -> list[float]:
        return [sum(a * math.sin(2 * math.pi * f * t + ph) for f, ph, a in w) for w in waves_py]

    def glance(t: float) -> float:
        total = 0.0
        # only events that started in the last 8 s can still act (a glance lasts < 4 s)
        for t0, r in glances[bisect.bisect_left(glance_t, t - 8.0):bisect.bisect_right(glance_t, t)]:
            # in a room most glances go towards the middle (right on a clockwise lap)
            towards = 0.75 if scene.kind == "room" else 0.5
            inner = 1 if spec.clockwise else -1
            amp = math.radians(12 + 23 * r[0]) * (inner if r[1] < towards else -inner)
            ramp, hold = 0.6 + 0.6 * r[2], 0.4 + 1.8 * r[3]
            x = t - t0
            if x < ramp:
                total += amp * _smoothstep(x / ramp)
            elif x < ramp + hold:
                total += amp
            else:
                total += amp * (1 - _smoothstep((x - ramp - hold) / ramp))
        return total

    def jolt(t: float) -> tuple[float, float]:
        roll = pitch = 0.0
        for t0, r in jolts[bisect.bisect_left(jolt_t, t - 1.5):bisect.bisect_right(jolt_t, t)]:
            x = t - t0
            if 0 <= x < 1.5:
                env = math.exp(-x / 0.25) * math.sin(2 * math.pi * (3 + 4 * r[0]) * x)
                roll += math.radians(1.0 + 2.5 * r[1]) * env * (1 if r[3] < 0.5 else -1)
                pitch += math.radians(0.5 + 1.5 * r[2]) * env
        return roll, pitch

    def speed(s: float, t: float) -> float:
        on_arc = loop_point(spec, s)[3]
        v = spec.speed * (1 + 0.15 * math.sin(2 * math.pi * speed_f * t + speed_p))
        return v * (0.45 if on_arc else 1.0)

    poses: list[Pose] = []
    s = s0 - speed(s0, 0.0) * dt
    for i in range(-1, last):
        t = i * dt
        x, z, heading, _ = loop_point(spec, s)
        w_roll, w_pitch, w_yaw, w_h, w_sway = wobble(t)
        j_roll, j_pitch = jolt(t)
        rx, rz = math.cos(heading), -math.sin(heading)
        pos = (x + w_sway * rx, spec.height + w_h, z + w_sway * rz)
        pose = Pose(pos, heading + glance(t) + w_yaw, pitch0 + w_pitch + j_pitch, w_roll + j_roll)
        if i >= start:
            poses.append(pose)
        s = (s + speed(s, t) * dt) % per
    return poses
