"""The DragonBones 5.x runtime's arithmetic, as DragonBonesJS (MIT; commit
64b6c69) computes it: bone transforms (``geom/Transform.ts``), world matrices
with the inherit flags (``Bone._updateGlobalTransformMatrix``), the bone sort
that puts IK targets first (``ArmatureData.sortBones``), the IK solvers
(``IKConstraint._computeA`` and ``_computeB``) and the tweens of a bone
timeline (``TweenTimelineState``). The DragonBones importer evaluates a
skeleton with it frame by frame, where ccm's own ``W_parent · L`` cannot say
what the runtime does (IK, bones that do not inherit rotation or scale).

Everything here is in the runtime's own frame: y down, angles in radians,
positive clockwise on screen. A matrix is the runtime's ``Matrix``, the
tuple ``(a, b, c, d, tx, ty)`` (scalar arithmetic: a skeleton is evaluated
bone by bone, and tuples are several times faster than small numpy arrays
there); `to_array` gives the (3, 3) ``[[a, c, tx], [b, d, ty], [0, 0, 1]]``
acting on column vectors, and ``concat`` (parent applied after) is
``parent @ local``. The runtime stores keys and vertices as float32; this
keeps the file's float64 values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

PI = math.pi
PI_D = 2.0 * math.pi
PI_Q = math.pi / 4.0
DEG_RAD = math.pi / 180.0

# Tween types (``TweenType`` in DragonBones.ts).
NONE, LINE, CURVE, QUAD_IN, QUAD_OUT, QUAD_IN_OUT = 0, 1, 2, 3, 4, 5


def normalize_radian(value: float) -> float:
    """``Transform.normalizeRadian``: into (-π, π], with JavaScript's ``%``."""
    value = math.fmod(value + PI, PI_D)
    return value - PI if value > 0.0 else value + PI


def _atan_ratio(num: float, den: float) -> float:
    """``Math.atan(num / den)`` with JavaScript's division by zero."""
    if den == 0.0:
        if num == 0.0:
            return math.nan
        return math.copysign(PI / 2.0, num) * (1.0 if math.copysign(1.0, den) > 0 else -1.0)
    return math.atan(num / den)


@dataclass
class Transform:
    """The runtime's ``Transform``: ``skew`` is skX − skY, ``rotation`` is skY."""

    x: float = 0.0
    y: float = 0.0
    skew: float = 0.0
    rotation: float = 0.0
    scale_x: float = 1.0
    scale_y: float = 1.0

    def matrix(self) -> tuple:
        """``Transform.toMatrix``."""
        a, b = math.cos(self.rotation), math.sin(self.rotation)
        if self.skew == 0.0:
            c, d = -b, a
        else:
            c, d = -math.sin(self.skew + self.rotation), math.cos(self.skew + self.rotation)
        sx, sy = self.scale_x, self.scale_y
        return (a * sx, b * sx, c * sy, d * sy, self.x, self.y)

    def copy(self) -> Transform:
        return replace(self)


def parse_transform(x=0.0, y=0.0, skx_deg=0.0, sky_deg=0.0, sx=1.0, sy=1.0) -> Transform:
    """``ObjectDataParser._parseTransform`` from a file's degrees."""
    rotation = normalize_radian(sky_deg * DEG_RAD)
    skew = normalize_radian(skx_deg * DEG_RAD) - rotation
    return Transform(x, y, skew, rotation, sx, sy)


def concat(parent: tuple, local: tuple) -> tuple:
    """``local.concat(parent)``: the parent applied after."""
    pa, pb, pc, pd, px, py = parent
    a, b, c, d, x, y = local
    return (
        pa * a + pc * b,
        pb * a + pd * b,
        pa * c + pc * d,
        pb * c + pd * d,
        pa * x + pc * y + px,
        pb * x + pd * y + py,
    )


def to_array(m: tuple) -> np.ndarray:
    """A matrix tuple as (3, 3)."""
    a, b, c, d, x, y = m
    return np.array([[a, c, x], [b, d, y], [0.0, 0.0, 1.0]])


def from_array(m: np.ndarray) -> tuple:
    """A (3, 3) matrix as the runtime's tuple."""
    return (m[0, 0], m[1, 0], m[0, 1], m[1, 1], m[0, 2], m[1, 2])


def from_matrix(m: tuple, backup: Transform) -> Transform:
    """``Transform.fromMatrix``: ``backup`` is the transform being overwritten,
    whose scale signs decide how a negative scale is read."""
    a, b, c, d = m[:4]
    rotation = _atan_ratio(b, a)
    skew_x = _atan_ratio(-c, d)
    sx = a / math.cos(rotation) if -PI_Q < rotation < PI_Q else b / math.sin(rotation)
    sy = d / math.cos(skew_x) if -PI_Q < skew_x < PI_Q else -c / math.sin(skew_x)
    if backup.scale_x >= 0.0 and sx < 0.0:
        sx, rotation = -sx, rotation - PI
    if backup.scale_y >= 0.0 and sy < 0.0:
        sy, skew_x = -sy, skew_x - PI
    return Transform(m[4], m[5], skew_x - rotation, rotation, sx, sy)


@dataclass
class Bone:
    """A bone's setup data (``BoneData``)."""

    name: str
    parent: int | None
    origin: Transform
    length: float = 0.0
    inherit_translation: bool = True
    inherit_rotation: bool = True
    inherit_scale: bool = True
    inherit_reflection: bool = True

    @property
    def inherits_all(self) -> bool:
        return self.inherit_translation and self.inherit_rotation and self.inherit_scale


@dataclass
class IK:
    """An IK constraint (``IKConstraintData``): with ``bone`` None it turns
    ``root`` alone (chain 0), else ``root`` is the bone's parent (chain 1)."""

    name: str
    target: int
    root: int
    bone: int | None
    bend_positive: bool = True
    weight: float = 1.0


def sort_bones(bones: list[Bone], iks: list[IK]) -> list[int] | None:
    """``ArmatureData.sortBones``: parents first, and an IK root after its
    target. None when no such order exists (the runtime would loop forever)."""
    total = len(bones)
    placed: list[int] = []
    done = [False] * total
    index, stalled = 0, 0
    while len(placed) < total:
        k = index
        index = (index + 1) % total
        if done[k]:
            continue
        waits = any(ik.root == k and not done[ik.target] for ik in iks)
        parent = bones[k].parent
        if waits or (parent is not None and not done[parent]):
            stalled += 1
            if stalled > total:
                return None
            continue
        placed.append(k)
        done[k] = True
        stalled = 0
    return placed


@dataclass
class Pose:
    """One evaluation: per bone its world matrix (a tuple) and the runtime's
    ``global`` transform (what children and IK read of it); ``world`` is the
    matrices as (B, 3, 3)."""

    matrices: list[tuple]
    globals: list[Transform]
    world: np.ndarray = field(init=False)

    def __post_init__(self):
        m = np.array(self.matrices, dtype=np.float64).reshape(-1, 6)
        self.world = np.zeros((len(m), 3, 3))
        self.world[:, 0, 0], self.world[:, 1, 0] = m[:, 0], m[:, 1]
        self.world[:, 0, 1], self.world[:, 1, 1] = m[:, 2], m[:, 3]
        self.world[:, 0, 2], self.world[:, 1, 2] = m[:, 4], m[:, 5]
        self.world[:, 2, 2] = 1.0


class Skeleton:
    """An armature's bones and IK constraints, evaluated as the runtime does.

    Parameters
    ----------
    bones : list of Bone, in the file's order
    iks : list of IK, in the file's order (the runtime's constraint order)
    order : the update order from `sort_bones`
    """

    def __init__(self, bones: list[Bone], iks: list[IK], order: list[int]):
        self.bones, self.iks, self.order = bones, iks, order
        self._by_root: dict[int, list[int]] = {}
        for n, ik in enumerate(iks):
            self._by_root.setdefault(ik.root, []).append(n)

    def evaluate(self, animation_pose=None, ik_state=None) -> Pose:
        """World matrices for one frame.

        Parameters
        ----------
        animation_pose : list of Transform or None, per bone, the animation's
            additive offsets (x, y, skew, rotation added; scales multiplied);
            None is the setup pose
        ik_state : list of (bend_positive, weight) per constraint, or None for
            the constraints' own values
        """
        n = len(self.bones)
        matrices: list[tuple | None] = [None] * n
        globals_: list[Transform | None] = [None] * n
        for k in self.order:
            for c in self._by_root.get(k, ()):
                ik = self.iks[c]
                bend, weight = (ik.bend_positive, ik.weight) if ik_state is None else ik_state[c]
                self._ensure(ik.root, animation_pose, matrices, globals_)
                if ik.bone is None:
                    self._compute_a(ik, weight, matrices, globals_)
                else:
                    self._ensure(ik.bone, animation_pose, matrices, globals_)
                    self._compute_b(ik, bend, weight, matrices, globals_)
            self._ensure(k, animation_pose, matrices, globals_)
        return Pose(matrices, globals_)

    def _ensure(self, k, animation_pose, matrices, globals_) -> None:
        if matrices[k] is None:
            pose = None if animation_pose is None else animation_pose[k]
            matrices[k], globals_[k] = self._bone_world(k, pose, matrices, globals_)

    def _bone_world(self, k, pose: Transform | None, matrices, globals_):
        """``Bone._updateGlobalTransformMatrix`` (additive offset mode, no flips)."""
        bone = self.bones[k]
        o = bone.origin
        p = pose if pose is not None else Transform()
        g = Transform(
            o.x + p.x,
            o.y + p.y,
            o.skew + p.skew,
            o.rotation + p.rotation,
            o.scale_x * p.scale_x,
            o.scale_y * p.scale_y,
        )
        if bone.parent is None:
            return g.matrix(), g
        parent_m = matrices[bone.parent]
        parent_g = globals_[bone.parent]
        if bone.inherit_scale:
            if not bone.inherit_rotation:
                g.rotation -= parent_g.rotation
            m = concat(parent_m, g.matrix())
            if not bone.inherit_translation:
                m = (*m[:4], g.x, g.y)
            return m, from_matrix(m, g)
        pa, pb, pc, pd, px, py = parent_m
        if bone.inherit_translation:
            x, y = g.x, g.y
            g.x = pa * x + pc * y + px
            g.y = pb * x + pd * y + py
        if bone.inherit_rotation:
            rotation = g.rotation + parent_g.rotation
            if parent_g.scale_x < 0.0:
                rotation += PI
            det = pa * pd - pb * pc
            if det < 0.0:
                rotation -= g.rotation * 2.0
                if bone.inherit_reflection:
                    g.skew += PI
            g.rotation = rotation
        return g.matrix(), g

    def _compute_a(self, ik: IK, weight, matrices, globals_) -> None:
        """``IKConstraint._computeA``: turn the root towards the target."""
        target = globals_[ik.target]
        g = globals_[ik.root]
        radian = math.atan2(target.y - g.y, target.x - g.x)
        if g.scale_x < 0.0:
            radian += PI
        g.rotation += normalize_radian(radian - g.rotation) * weight
        matrices[ik.root] = g.matrix()

    def _compute_b(self, ik: IK, bend_positive, weight, matrices, globals_) -> None:
        """``IKConstraint._computeB``: the two-bone solve, root then bone."""
        bone = self.bones[ik.bone]
        target = globals_[ik.target]
        pg = globals_[ik.root]
        g = globals_[ik.bone]
        m = matrices[ik.bone]
        x, y = m[0] * bone.length, m[1] * bone.length
        l_ll = x * x + y * y
        l_l = math.sqrt(l_ll)
        dx, dy = g.x - pg.x, g.y - pg.y
        l_pp = dx * dx + dy * dy
        l_p = math.sqrt(l_pp)
        raw_radian = g.rotation
        raw_parent_radian = pg.rotation
        raw_radian_a = math.atan2(dy, dx)
        dx, dy = target.x - pg.x, target.y - pg.y
        l_tt = dx * dx + dy * dy
        l_t = math.sqrt(l_tt)
        if l_l + l_p <= l_t or l_t + l_l <= l_p or l_t + l_p <= l_l:
            radian_a = math.atan2(target.y - pg.y, target.x - pg.x)
            if not l_l + l_p <= l_t and l_p < l_l:
                radian_a += PI
        else:
            h = (l_pp - l_ll + l_tt) / (2.0 * l_tt)
            r = math.sqrt(l_pp - h * h * l_tt) / l_t
            hx, hy = pg.x + dx * h, pg.y + dy * h
            rx, ry = -dy * r, dx * r
            is_ppr = False
            grand = self.bones[ik.root].parent
            if grand is not None:
                gm = matrices[grand]
                is_ppr = gm[0] * gm[3] - gm[1] * gm[2] < 0.0
            if is_ppr != bend_positive:
                g.x, g.y = hx - rx, hy - ry
            else:
                g.x, g.y = hx + rx, hy + ry
            radian_a = math.atan2(g.y - pg.y, g.x - pg.x)
        d_r = normalize_radian(radian_a - raw_radian_a)
        pg.rotation = raw_parent_radian + d_r * weight
        matrices[ik.root] = pg.matrix()
        current_a = raw_radian_a + d_r * weight
        g.x = pg.x + math.cos(current_a) * l_p
        g.y = pg.y + math.sin(current_a) * l_p
        radian_b = math.atan2(target.y - g.y, target.x - g.x)
        if g.scale_x < 0.0:
            radian_b += PI
        g.rotation = (
            pg.rotation
            + raw_radian
            - raw_parent_radian
            + normalize_radian(radian_b - d_r - raw_radian) * weight
        )
        matrices[ik.bone] = g.matrix()


# -- timelines -----------------------------------------------------------------


@dataclass
class Key:
    """One parsed key frame (``_parseTweenFrame``): where it starts, in whole
    frames, its tween and its values (radians for rotations)."""

    start: int
    tween: int
    values: tuple
    easing: float = 0.0
    samples: tuple = ()  # curve samples in 1/10000 (the frame array's Int16)


def frame_starts(durations: list[int], frame_count: int) -> list[tuple[int, int]]:
    """``_parseTimeline``'s walk over the animation's frames: (start, frames)
    of the keys that it reaches; a key past the end is never read."""
    out: list[tuple[int, int]] = []
    start, count, k = 0, 0, 0
    for i in range(frame_count + 1):
        if start + count <= i and k < len(durations):
            start = i
            count = frame_count - start if k == len(durations) - 1 else durations[k]
            out.append((start, count))
            k += 1
    return out


#: ``tweenEasing`` that means no tween (the parser's ``noTween``).
NO_TWEEN = -2.0


def tween_of(tween_easing, curve, frames: int) -> tuple[int, float, tuple]:
    """The tween of a key that lasts ``frames`` frames: (type, easing,
    samples), with the runtime's rounding (easing to 1/100, curve samples to
    1/10000). ``curve`` is a list of control points whose end points are
    implied (length 4 + 6k, as DragonBones 5 writes them; `curve_shape`)."""
    if frames <= 0:
        return NONE, 0.0, ()
    if curve is not None:
        samples = sample_curve(curve, frames + 1)
        return CURVE, 0.0, tuple(round_half_up(s * 10000.0) for s in samples)
    if tween_easing is None or tween_easing == NO_TWEEN:
        return NONE, 0.0, ()
    if tween_easing == 0.0:
        return LINE, 0.0, ()
    if tween_easing < 0.0:
        return QUAD_IN, round_half_up(-tween_easing * 100.0) * 0.01, ()
    if tween_easing <= 1.0:
        return QUAD_OUT, round_half_up(tween_easing * 100.0) * 0.01, ()
    return QUAD_IN_OUT, round_half_up(tween_easing * 100.0 - 100.0) * 0.01, ()


def curve_shape(curve) -> bool:
    """Whether ``curve`` has the shape the runtime reads correctly: 4 + 6k
    numbers (its end points implied). A curve with explicit end points gets a
    negative sample count in ``_parseTweenFrame``, and the runtime then reads
    outside its samples."""
    return len(curve) >= 4 and len(curve) % 6 == 4


def round_half_up(x: float) -> int:
    """JavaScript's ``Math.round``."""
    return math.floor(x + 0.5)


def _curve_point(x1, y1, x2, y2, x3, y3, x4, y4, t):
    l_t = 1.0 - t
    pow_a, pow_b = l_t * l_t, t * t
    k_a, k_b, k_c, k_d = l_t * pow_a, 3.0 * t * pow_a, 3.0 * l_t * pow_b, t * pow_b
    return k_a * x1 + k_b * x2 + k_c * x3 + k_d * x4, k_a * y1 + k_b * y2 + k_c * y3 + k_d * y4


def sample_curve(curve: list[float], count: int) -> list[float]:
    """``ObjectDataParser._samplingEasingCurve`` for a curve of `curve_shape`:
    ``count`` samples of the easing at x = (i + 1) / (count + 1), by
    bisection to 1e-4 on the curve's parameter."""
    n = len(curve)
    out = []
    step = -2
    for i in range(count):
        t = (i + 1) / (count + 1)
        while (curve[step + 6] if step + 6 < n else 1.0) < t:
            step += 6
        inside = step >= 0 and step + 6 < n
        x1 = curve[step] if inside else 0.0
        y1 = curve[step + 1] if inside else 0.0
        x4 = curve[step + 6] if inside else 1.0
        y4 = curve[step + 7] if inside else 1.0
        x2, y2, x3, y3 = curve[step + 2], curve[step + 3], curve[step + 4], curve[step + 5]
        lower, higher = 0.0, 1.0
        py = 0.0
        while higher - lower > 0.0001:
            percentage = (higher + lower) * 0.5
            px, py = _curve_point(x1, y1, x2, y2, x3, y3, x4, y4, percentage)
            if t - px > 0.0:
                lower = percentage
            else:
                higher = percentage
        out.append(py)
    return out


def eased(key: Key, progress: float) -> float:
    """``TweenTimelineState._onUpdateFrame``: the eased progress of a key."""
    if key.tween == CURVE:
        return curve_value(progress, key.samples)
    if key.tween in (QUAD_IN, QUAD_OUT, QUAD_IN_OUT):
        if key.tween == QUAD_IN:
            value = progress**2.0
        elif key.tween == QUAD_OUT:
            value = 1.0 - (1.0 - progress) ** 2.0
        else:
            value = 0.5 * (1.0 - math.cos(progress * PI))
        return (value - progress) * key.easing + progress
    return progress


def curve_value(progress: float, samples: tuple) -> float:
    """``TweenTimelineState._getEasingCurveValue``: 0, the samples and 1 at
    progress 0, 1/(n+1), ..., 1, joined by lines."""
    if progress <= 0.0:
        return 0.0
    if progress >= 1.0:
        return 1.0
    segments = len(samples) + 1
    i = math.floor(progress * segments)
    lo = 0.0 if i == 0 else samples[i - 1]
    hi = 10000.0 if i == segments - 1 else samples[i]
    return (lo + (hi - lo) * (progress * segments - i)) * 0.0001


@dataclass
class Timeline:
    """A bone timeline's keys and how its last key ends: ``loop`` when the
    runtime tweens the last key back to the first (the animation repeats)."""

    keys: list[Key]
    frame_count: int
    frame_rate: float
    loop: bool
    rotation: bool = False  # the last-to-first difference is normalized

    def value(self, time: float) -> tuple:
        """The timeline's values at ``time`` seconds (0 ≤ time ≤ duration)."""
        keys = self.keys
        if len(keys) == 1:
            return keys[0].values
        # Frame positions as the runtime's frame index; a time a rounding
        # error short of a key is at that key.
        frame = math.floor(time * self.frame_rate + 1e-9)
        k = 0
        while k + 1 < len(keys) and keys[k + 1].start <= frame:
            k += 1
        key = keys[k]
        last = k == len(keys) - 1
        if key.tween == NONE or (last and not self.loop):
            return key.values
        position = key.start / self.frame_rate
        if last:
            end = self.frame_count / self.frame_rate
            nxt = keys[0].values
        else:
            end = keys[k + 1].start / self.frame_rate
            nxt = keys[k + 1].values
        if end - position <= 0.0:
            return key.values
        diff = [b - a for a, b in zip(key.values, nxt, strict=True)]
        if last and self.rotation:
            diff = [normalize_radian(d) for d in diff]
        progress = eased(key, (time - position) / (end - position))
        return tuple(a + d * progress for a, d in zip(key.values, diff, strict=True))
