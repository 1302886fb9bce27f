"""Our MJCF humanoid, built with ``MjSpec``.

Geometry is the DeepMimic humanoid (``humanoid.urdf``, the 15-body character of
Peng et al. 2018), converted from Y-up to Z-up and scaled uniformly so that the
standing character is 1.70 m tall, as in the paper (§7).

Segment masses are the adjusted male segment inertia parameters of
de Leva, P. (1996), "Adjustments to Zatsiorsky-Seluyanov's segment inertia
parameters", J. Biomechanics 29(9):1223-1230, Table 4 (males), applied to a
70 kg adult:

    head+neck 6.94 %, upper+middle trunk 32.29 %, lower trunk (pelvis) 11.17 %,
    thigh 14.16 %, shank 4.33 %, foot 1.37 %, upper arm 2.71 %, forearm 1.62 %,
    hand 0.61 %  (sum 100 %)

Inertias follow from each segment's collision shape at that mass.

Every ball joint is driven by three position servos (gear (1,0,0), (0,1,0),
(0,0,1)) whose control is the rotation vector of the target quaternion; a
hinge has one. Every servo has kd = kp/10 and a torque limit. The integrator is
``implicitfast`` at 2 ms, and friction is 0.8, as in the paper.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from terrain_runner.character import skeleton

# DeepMimic humanoid.urdf dimensions (its own units, loaded by pybullet at
# globalScaling=0.25). Converted Y-up -> Z-up: (x, y, z)_dm -> (x, -z, y)_mj.
_DM = {
    "root_to_chest": 0.944604,
    "chest_to_neck": 0.895576,
    "hip_lateral": 0.339548,
    "hip_to_knee": 1.686184,
    "knee_to_ankle": 1.639480,
    "shoulder": (-0.096200, 0.732440, 0.974000),  # (x, lateral, up)
    "shoulder_to_elbow": 1.099152,
    "elbow_to_wrist": 1.035788,
    "pelvis_sphere": (0.28, 0.36),  # (centre height, radius)
    "chest_sphere": (0.48, 0.44),
    "head_sphere": (0.70, 0.41),
    "thigh_capsule": (0.84, 1.20, 0.22),  # (centre depth, cylinder length, radius)
    "shin_capsule": (0.80, 1.24, 0.20),
    "upper_arm_capsule": (0.56, 0.72, 0.18),
    "forearm_capsule": (0.48, 0.54, 0.16),
    "hand_sphere": 0.16,
    "foot_box_centre": (0.18, -0.09),  # (forward, up)
    "foot_box_size": (0.708, 0.36, 0.22),  # full (length, width, height)
}
# Standing height in DeepMimic units: ankle->sole + shin + thigh + pelvis->head top.
_DM_SOLE = -_DM["foot_box_centre"][1] + _DM["foot_box_size"][2] / 2
_DM_HEIGHT = (
    _DM_SOLE
    + _DM["knee_to_ankle"]
    + _DM["hip_to_knee"]
    + _DM["root_to_chest"]
    + _DM["chest_to_neck"]
    + _DM["head_sphere"][0]
    + _DM["head_sphere"][1]
)

#: de Leva (1996) male mass fractions, per body of our skeleton.
MASS_FRACTIONS = {
    "pelvis": 0.1117,
    "torso": 0.3229,
    "head": 0.0694,
    "thigh": 0.1416,
    "shin": 0.0433,
    "foot": 0.0137,
    "upper_arm": 0.0271,
    "forearm": 0.0162,
    "hand": 0.0061,
}


@dataclass(frozen=True)
class ServoGains:
    """Position-servo gain (N·m/rad) and torque limit (N·m) of one joint."""

    kp: float
    torque_limit: float

    def __post_init__(self) -> None:
        if not (self.kp > 0 and self.torque_limit > 0):
            raise ValueError(f"servo gains must be positive, got {self}")


def _default_gains() -> dict[str, ServoGains]:
    # Stiff enough to hold a 70 kg adult on one leg at 2 ms implicitfast;
    # torque limits are those of an athletic adult (hip/knee peak joint torques
    # in sprinting are 250-300 N·m).
    g = {
        "chest": ServoGains(1000.0, 400.0),
        "neck": ServoGains(150.0, 60.0),
        "hip": ServoGains(800.0, 350.0),
        "knee": ServoGains(800.0, 350.0),
        "ankle": ServoGains(500.0, 200.0),
        "shoulder": ServoGains(300.0, 120.0),
        "elbow": ServoGains(200.0, 80.0),
    }
    return g


@dataclass(frozen=True)
class HumanoidConfig:
    """Everything that defines the character.

    ``kd_ratio`` is kd/kp (the paper's and ALGORITHMS.md's kd = kp/10).
    """

    height: float = 1.70
    mass: float = 70.0
    friction: float = 0.8
    timestep: float = 0.002
    kd_ratio: float = 0.1
    armature: float = 0.01
    gains: dict[str, ServoGains] = field(default_factory=_default_gains)

    def __post_init__(self) -> None:
        for name in ("height", "mass", "friction", "timestep", "kd_ratio"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"HumanoidConfig.{name} must be positive, got {v}")
        missing = {"chest", "neck", "hip", "knee", "ankle", "shoulder", "elbow"} - set(self.gains)
        if missing:
            raise ValueError(f"HumanoidConfig.gains lacks {sorted(missing)}")

    @property
    def scale(self) -> float:
        """Metres per DeepMimic URDF unit."""
        return self.height / _DM_HEIGHT

    def gains_for(self, joint: str) -> ServoGains:
        """Gains of a joint by its name (``right_hip`` -> ``hip``)."""
        return self.gains[joint.removeprefix("right_").removeprefix("left_")]

    @property
    def standing_root_height(self) -> float:
        """Pelvis height in the zero pose with the soles on the ground."""
        return (_DM_SOLE + _DM["knee_to_ankle"] + _DM["hip_to_knee"]) * self.scale


def _mass(cfg: HumanoidConfig, segment: str) -> float:
    return MASS_FRACTIONS[segment] * cfg.mass


def build_humanoid_spec(cfg: HumanoidConfig | None = None) -> mujoco.MjSpec:
    """Return an ``MjSpec`` holding the humanoid above an empty world.

    The world (floor, obstacles) is added by :mod:`terrain_runner.world`.
    """
    cfg = cfg or HumanoidConfig()
    s = cfg.scale
    spec = mujoco.MjSpec()
    spec.modelname = "terrain_runner_humanoid"
    spec.option.timestep = cfg.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.compiler.degree = False

    # The character collides with the world but not with itself:
    # character geoms contype=1/conaffinity=0, world geoms contype=0/conaffinity=1.
    def geom(body, name, **kw):
        g = body.add_geom(name=name, contype=1, conaffinity=0, condim=3, **kw)
        g.friction = np.array([cfg.friction, 0.005, 0.0001])
        g.rgba = np.array([0.85, 0.62, 0.45, 1.0])
        return g

    def capsule(body, name, centre_depth, length, radius, mass):
        top = -(centre_depth - length / 2) * s
        bottom = -(centre_depth + length / 2) * s
        return geom(
            body,
            name,
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            fromto=np.array([0, 0, top, 0, 0, bottom]),
            size=np.array([radius * s, 0, 0]),
            mass=mass,
        )

    def sphere(body, name, centre, radius, mass):
        return geom(
            body,
            name,
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            pos=np.asarray(centre, float),
            size=np.array([radius * s, 0, 0]),
            mass=mass,
        )

    def ball(body, name):
        j = body.add_joint(name=name, type=mujoco.mjtJoint.mjJNT_BALL)
        j.armature = cfg.armature
        return j

    def hinge(body, name, axis, lo, hi):
        j = body.add_joint(
            name=name,
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=np.asarray(axis, float),
            range=np.array([lo, hi]),
        )
        j.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        j.armature = cfg.armature
        return j

    def site(body, name, pos):
        return body.add_site(name=name, pos=np.asarray(pos, float), size=np.array([0.02, 0, 0]))

    # --- trunk -------------------------------------------------------------
    h_root = cfg.standing_root_height
    pelvis = spec.worldbody.add_body(name="pelvis", pos=np.array([0, 0, h_root]))
    pelvis.add_freejoint(name="root")
    zc, r = _DM["pelvis_sphere"]
    sphere(pelvis, "pelvis", (0, 0, zc * s), r, _mass(cfg, "pelvis"))
    site(pelvis, "root", (0, 0, 0))

    torso = pelvis.add_body(name="torso", pos=np.array([0, 0, _DM["root_to_chest"] * s]))
    ball(torso, "chest")
    site(torso, "chest", (0, 0, 0))
    zc, r = _DM["chest_sphere"]
    sphere(torso, "torso", (0, 0, zc * s), r, _mass(cfg, "torso"))

    head = torso.add_body(name="head", pos=np.array([0, 0, _DM["chest_to_neck"] * s]))
    ball(head, "neck")
    site(head, "neck", (0, 0, 0))
    zc, r = _DM["head_sphere"]
    sphere(head, "head", (0, 0, zc * s), r, _mass(cfg, "head"))
    site(head, "head", (0, 0, zc * s))
    site(head, "head_top", (0, 0, (zc + r) * s))

    # --- legs and arms, right (y < 0) then left ----------------------------
    for side, sign in (("right", -1.0), ("left", 1.0)):
        thigh = pelvis.add_body(
            name=f"{side}_thigh", pos=np.array([0, sign * _DM["hip_lateral"] * s, 0])
        )
        ball(thigh, f"{side}_hip")
        capsule(thigh, f"{side}_thigh", *_DM["thigh_capsule"], _mass(cfg, "thigh"))
        site(thigh, f"{side}_hip", (0, 0, 0))

        shin = thigh.add_body(name=f"{side}_shin", pos=np.array([0, 0, -_DM["hip_to_knee"] * s]))
        # positive knee angle flexes (foot moves backwards)
        hinge(shin, f"{side}_knee", (0, 1, 0), 0.0, np.deg2rad(160))
        capsule(shin, f"{side}_shin", *_DM["shin_capsule"], _mass(cfg, "shin"))
        site(shin, f"{side}_knee", (0, 0, 0))

        foot = shin.add_body(name=f"{side}_foot", pos=np.array([0, 0, -_DM["knee_to_ankle"] * s]))
        ball(foot, f"{side}_ankle")
        fx, fz = _DM["foot_box_centre"]
        L, W, H = _DM["foot_box_size"]
        geom(
            foot,
            f"{side}_foot",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=np.array([fx * s, 0, fz * s]),
            size=np.array([L / 2 * s, W / 2 * s, H / 2 * s]),
            mass=_mass(cfg, "foot"),
        )
        sole = (fz - H / 2) * s
        site(foot, f"{side}_ankle", (0, 0, 0))
        site(foot, f"{side}_toe", ((fx + L / 2) * s, 0, sole))
        site(foot, f"{side}_heel", ((fx - L / 2) * s, 0, sole))

        sx, sy, sz = _DM["shoulder"]
        upper = torso.add_body(
            name=f"{side}_upper_arm", pos=np.array([sx * s, sign * sy * s, sz * s])
        )
        ball(upper, f"{side}_shoulder")
        capsule(upper, f"{side}_upper_arm", *_DM["upper_arm_capsule"], _mass(cfg, "upper_arm"))
        site(upper, f"{side}_shoulder", (0, 0, 0))

        fore = upper.add_body(
            name=f"{side}_forearm", pos=np.array([0, 0, -_DM["shoulder_to_elbow"] * s])
        )
        # positive elbow angle flexes (forearm swings forwards)
        hinge(fore, f"{side}_elbow", (0, -1, 0), 0.0, np.deg2rad(160))
        capsule(fore, f"{side}_forearm", *_DM["forearm_capsule"], _mass(cfg, "forearm"))
        site(fore, f"{side}_elbow", (0, 0, 0))

        hand = fore.add_body(name=f"{side}_hand", pos=np.array([0, 0, -_DM["elbow_to_wrist"] * s]))
        sphere(hand, f"{side}_hand", (0, 0, 0), _DM["hand_sphere"], _mass(cfg, "hand"))
        site(hand, f"{side}_wrist", (0, 0, 0))

    # --- servos ------------------------------------------------------------
    for j in skeleton.JOINTS:
        g = cfg.gains_for(j.name)
        axes = np.eye(3) if j.kind == skeleton.BALL else np.eye(1)
        suffixes = ("x", "y", "z") if j.kind == skeleton.BALL else ("",)
        for axis, suffix in zip(axes, suffixes, strict=True):
            name = f"{j.name}_{suffix}" if suffix else j.name
            act = spec.add_actuator(name=name, target=j.name)
            act.trntype = mujoco.mjtTrn.mjTRN_JOINT
            gear = np.zeros(6)
            gear[: len(axis)] = axis
            act.gear = gear
            act.set_to_position(kp=g.kp, kv=cfg.kd_ratio * g.kp)
            act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
            act.forcerange = np.array([-g.torque_limit, g.torque_limit])
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE

    # --- sensors -------------------------------------------------------------
    # Whole-body CoM and its velocity, and per body "is it touching anything"
    # (the world is the only thing it can touch). These make the sensory
    # quantities of the paper available from batched rollouts (sensordata).
    spec.add_sensor(
        name="com",
        type=mujoco.mjtSensor.mjSENS_SUBTREECOM,
        objtype=mujoco.mjtObj.mjOBJ_BODY,
        objname="pelvis",
    )
    spec.add_sensor(
        name="com_vel",
        type=mujoco.mjtSensor.mjSENS_SUBTREELINVEL,
        objtype=mujoco.mjtObj.mjOBJ_BODY,
        objname="pelvis",
    )
    for body in skeleton.BODY_NAMES:
        spec.add_sensor(
            name=f"contact_{body}",
            type=mujoco.mjtSensor.mjSENS_CONTACT,
            objtype=mujoco.mjtObj.mjOBJ_BODY,
            objname=body,
            intprm=[1, 0, 1],  # data = found, reduce = none, num = 1
        )
    return spec


def build_humanoid_model(cfg: HumanoidConfig | None = None) -> mujoco.MjModel:
    """Compile the humanoid alone on an infinite floor (for tests and demos)."""
    spec = build_humanoid_spec(cfg)
    add_floor(spec, friction=(cfg or HumanoidConfig()).friction)
    return spec.compile()


def add_floor(spec: mujoco.MjSpec, *, friction: float = 0.8) -> None:
    """Add the infinite ground plane (z = 0), a checker floor and a light."""
    tex = spec.add_texture(
        name="grid",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=np.array([0.32, 0.36, 0.40]),
        rgb2=np.array([0.42, 0.46, 0.50]),
        width=512,
        height=512,
    )
    mat = spec.add_material(name="grid", texrepeat=np.array([1.0, 1.0]), reflectance=0.05)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
    floor = spec.worldbody.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=np.array([0, 0, 0.05]),
        contype=0,
        conaffinity=1,
        material="grid",
    )
    floor.friction = np.array([friction, 0.005, 0.0001])
    spec.worldbody.add_light(
        name="sun",
        pos=np.array([0.0, 0.0, 10.0]),
        dir=np.array([0.2, 0.3, -1.0]),
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
    )
