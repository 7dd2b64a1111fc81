"""Tolerances, in one place (as trimesh's `constants.tol`)."""

#: Weights must sum to 1 within this (docs/method.md).
WEIGHT_SUM = 1e-6
#: A vertex is rigid (fixed) when one weight is at least 1 - RIGID.
RIGID = 1e-9
#: Below this fraction of the rig's size a spline tangent has no direction.
TANGENT = 1e-12
#: A 2x2 linear part is singular when |det| <= SINGULAR * (its largest entry)^2.
SINGULAR = 1e-12
#: A frame's pose equals a named pose when every channel is within this.
POSE_MATCH = 1e-9
#: DQS: the linear part of a relative motion must be a rotation within this.
RIGID_MOTION = 1e-9
#: Pose-space RBF: the system (Phi + lambda D) is singular above this condition number.
RBF_CONDITION = 1e12
#: Positions beyond this are refused before writing: a view box over them would overflow.
MAX_COORDINATE = 1e150

# -- importers (`ccm_cli.importers`) --------------------------------------------
# Engines store float32, so their files come with residues of a few 1e-7; these
# say which of them are noise to drop and which are a property ccm must refuse.

#: A glTF mesh is planar when no vertex is further than this (relative to the
#: mesh's bounding-box diagonal) from its best-fit plane: ccm rigs are 2D.
PLANAR = 1e-6
#: A joint's frame maps the mesh plane onto itself when its out-of-plane
#: entries are below this, relative to its largest entry.
IN_PLANE = 1e-6
#: A 2D linear part has skew (which ccm's T·R·S cannot say) when the cosine of
#: its columns exceeds this.
SKEW = 1e-9
#: Scales this close to 1 are 1: float32 rotations have columns a few 1e-7 off
#: unit length, which would otherwise read as a scale (non-rigid for DQS).
SCALE_SNAP = 1e-6
#: A joint's plane normal this close to a coordinate axis is that axis, so the
#: alignment is a signed permutation and scale channels stay per axis.
AXIS_SNAP = 1e-9
#: A best-fit plane normal this close to a coordinate axis is that axis, so an
#: axis-aligned mesh gets an exact basis instead of SVD noise.
NORMAL_SNAP = 1e-12
#: Below this length the up axis (+y) projected on the plane has no direction,
#: and +z is projected instead.
UP_PARALLEL = 1e-6
#: Entries of the plane basis below this are zero (keeps 1e-17 residues out of
#: the rig's note and its coordinates).
BASIS_ZERO = 1e-15
#: Quaternions whose dot product is within this of 1 are interpolated linearly
#: (then normalized): slerp divides by sin of their angle.
SLERP_LINEAR = 1e-12
#: A CUBICSPLINE segment is an exact ccm Bézier easing when every component
#: gives the same control ordinates within this (relative to the segment's size).
BEZIER_FIT = 1e-9
#: Hermite tangents below this (in channel units per second) are zero.
ZERO_TANGENT = 1e-12
#: Seconds: two key times closer than this are one time (resampling inside an
#: interval, adding loop-seam keys).
KEY_TIME = 1e-9
#: An untracked channel whose saved offset from the bind pose is below this
#: (degrees, scale factor, or relative to the mesh size for translation) gets
#: no constant track.
REST_OFFSET = 1e-9
#: Key times lie on a frame rate's grid when time × fps is within this of a
#: whole frame (float32 times are off by ~1e-7 s).
FPS_GRID = 1e-3
#: DragonBones: a ccm bind matrix equals the runtime's setup matrix, and ccm's
#: LBS its vertices, when they agree within this (relative to the largest
#: linear entry, or to the rig's size for positions); above it the import
#: says by how much they differ.
DB_MATCH = 1e-9
#: A floor under the scale of relative tests, so a zero matrix or a zero
#: tangent does not divide by zero.
TINY = 1e-300

# -- suggested clusters (`ccm_cli.suggest`) ---------------------------------------

#: Degrees: a suggested sample's bend within this of the limit of 150 is at the
#: limit (φ is measured from matrices, so a rotation of 150 reads 150 ± 1e-14).
BEND_LIMIT = 1e-9
