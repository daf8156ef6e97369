"""ArterEnv: the gymnasium env of ARTER stepping over a box (source report §6.1).

Actions: one value in [-1, 1] per controlled joint (``EnvConfig.controlled_joints``),
scaled to the joint's velocity limit; arm and leg joints are position servos on the
integrated command (they hold their pose at 0), wheels are velocity-driven (0 brakes).
Frozen joints get a zero command, so they hold their initial pose; external joints take
the command last given to :meth:`ArterEnv.set_external`.

Observations: the named features of :mod:`env.features`, raw values computed from MuJoCo
(:meth:`raw_features`) then normalized to [-1, 1] by the bounds of :mod:`env.bounds`,
derived from the model and the config (values beyond a bound are clipped). ``features``
maps each name to its index.

Episodes end on: leaving the slab ("fell"), tilting beyond ``max_tilt_deg`` ("tipped"),
a forbidden part touching the obstacle ("collision", with the part groups in
``info["struck_parts"]``), standing at the goal for
``goal_hold_s`` ("goal"; counted from the episode start or the restored state), or
NaN/diverging physics ("diverged", with ``info["diverged"] = True``); they are truncated
at ``max_steps`` ("time_limit"). Contacts are checked at the end of each control step.
``info["reason"]`` names why an episode ended and ``info["is_success"]`` is True on the step
it ends at the goal (False otherwise), the flag SB3 and RL Zoo read.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import gymnasium as gym
import mujoco  # MUJOCO_GL is already chosen: the env package's __init__ runs before this module
import numpy as np

from env._gl import ensure_headless_renderer
from env.bounds import normalization_bounds
from env.config import EnvConfig
from env.features import action_names, feature_names
from env.joints import ALL_JOINTS, PART_NAMES, WHEEL_JOINTS
from env.model import FLOOR_DEPTH, scene_xml, slab_x_range
from env.reward import AdaptiveReward
from env.robot_spec import JOINT_SPECS, WHEEL_HALF_WIDTH, WHEEL_RADIUS

STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION
BODY_PARTS: dict[str, str] = {
    "chassis": "chassis",
    "cabin": "cabin",
    "boom": "boom",
    "dipper": "dipper",
    "telescope": "telescope",
    "wrist": "wrist",
    "tilt_link": "wrist",
    "shovel": "shovel",
}
CONTACT_PARTS: tuple[str, ...] = ("chassis", *PART_NAMES)
DIVERGED_SPEED = 200.0  # m/s or rad/s: far beyond any actuator limit (wheels 4.45 rad/s)
SHADOW_MAP_PX = 512  # software rendering: a 2048 px map cost 3x the frame time


def _body_part(body_name: str) -> str | None:
    if body_name in BODY_PARTS:
        return BODY_PARTS[body_name]
    if body_name.endswith("_wheel"):
        return "wheels"
    if body_name.endswith("_knuckle"):
        return "steering"
    if body_name.endswith(("_hip", "_leg", "_extension", "_claw")):
        return "legs"
    return None


class ArterEnv(gym.Env):
    """ARTER on a narrow slab with a box obstacle and a goal beyond it."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 5}

    def __init__(
        self,
        config: EnvConfig | dict | None = None,
        render_mode: str | None = None,
        render_width: int = 640,
        render_height: int = 480,
        camera: str = "track",
        render_fast: bool = False,
    ) -> None:
        if isinstance(config, dict):
            config = EnvConfig.model_validate(config)
        self.config: EnvConfig = config or EnvConfig()
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.render_width, self.render_height, self.camera = render_width, render_height, camera
        # Mesa's software rasterizer does the rendering here. The default keeps shadows
        # (they show which wheels are off the ground) but drops multisampling and
        # reflections and draws a 512 px shadow map: 67 -> 21 ms per 320x240 frame
        # (measured on 2 loaded cores, 2026-12-18). fast also drops the shadows: 10 ms.
        self.render_fast = render_fast
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.config.control_dt)}

        self.model = mujoco.MjModel.from_xml_string(scene_xml(self.config))
        self.data = mujoco.MjData(self.model)
        self._renderer: mujoco.Renderer | None = None
        self._index_model()

        self.feature_names: list[str] = feature_names(self.config)
        self.features: dict[str, int] = {n: i for i, n in enumerate(self.feature_names)}
        self.action_names: list[str] = action_names(self.config)
        self._index_features()
        self.controlled_joints: list[str] = self.config.controlled_joints
        self._bounds_lo, self._bounds_hi = normalization_bounds(self.config, self.feature_names)

        n_act = len(self.controlled_joints)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(n_act,), dtype=np.float32)
        self.observation_space = gym.spaces.Box(
            -1.0, 1.0, shape=(len(self.feature_names),), dtype=np.float32
        )
        self._act_ids = np.array([self._actuator[j] for j in self.controlled_joints], dtype=int)
        self._act_scale = np.array([JOINT_SPECS[j].vmax for j in self.controlled_joints])
        self._act_dofs = np.array([self._dof[j] for j in self.controlled_joints], dtype=int)
        self._external: dict[str, float] = {j: 0.0 for j in self.config.external_joints}
        self._reward = AdaptiveReward(self.config.reward)
        self._steps = 0
        self._goal_steps = 0
        self._last_obs = np.zeros(len(self.feature_names), dtype=np.float32)

    # ------------------------------------------------------------------ model indexing
    def _index_model(self) -> None:
        m = self.model
        self._qpos = {j: int(m.jnt_qposadr[m.joint(j).id]) for j in ALL_JOINTS}
        self._dof = {j: int(m.jnt_dofadr[m.joint(j).id]) for j in ALL_JOINTS}
        self._actuator = {j: int(m.actuator(j).id) for j in ALL_JOINTS}
        self._servo_joints = [j for j in ALL_JOINTS if j not in WHEEL_JOINTS]
        self._servo_act_adr = np.array(
            [m.actuator_actadr[self._actuator[j]] for j in self._servo_joints], dtype=int
        )
        self._servo_qpos = np.array([self._qpos[j] for j in self._servo_joints], dtype=int)
        self.chassis_id = int(m.body("chassis").id)
        self.shovel_tip_id = int(m.site("shovel_tip").id)
        self.wheel_body_ids = np.array([m.body(w).id for w in WHEEL_JOINTS], dtype=int)
        self._front_wheels = self.wheel_body_ids[
            [WHEEL_JOINTS.index(w) for w in WHEEL_JOINTS if w.startswith("front_")]
        ]
        self._rear_wheels = self.wheel_body_ids[
            [WHEEL_JOINTS.index(w) for w in WHEEL_JOINTS if w.startswith("rear_")]
        ]
        self.obstacle_geom = int(m.geom("obstacle").id)
        self.slab_geom = int(m.geom("slab").id)
        self._wheel_geoms = {int(m.geom(w).id): w for w in WHEEL_JOINTS}
        # geom id -> index into CONTACT_PARTS (-1: world or unknown)
        self._geom_part = np.full(m.ngeom, -1, dtype=int)
        for g in range(m.ngeom):
            part = _body_part(m.body(m.geom_bodyid[g]).name)
            if part is not None:
                self._geom_part[g] = CONTACT_PARTS.index(part)
        allowed = set(self.config.collision_allowed)
        self._forbidden_parts = frozenset(p for p in CONTACT_PARTS if p not in allowed)
        self._qpos_rest = self.data.qpos.copy()
        for j in self._servo_joints:
            self._qpos_rest[self._qpos[j]] = JOINT_SPECS[j].rest
        x0, x1 = slab_x_range(self.config)
        self._slab = (x0, x1, self.config.slab_width / 2)
        # MuJoCo's instability detectors: on these it resets the data itself, so the counter
        # may be the only trace of a blow-up
        self._bad_state_warnings = [
            int(w)
            for w in (
                mujoco.mjtWarning.mjWARN_BADQPOS,
                mujoco.mjtWarning.mjWARN_BADQVEL,
                mujoco.mjtWarning.mjWARN_BADQACC,
            )
        ]

    def _index_features(self) -> None:
        """Slots of the observation filled straight from qpos / qvel / clearances (vectorized)."""
        names = self.feature_names
        q = [(i, self._qpos[n[2:]]) for i, n in enumerate(names) if n.startswith("q_")]
        dq = [(i, self._dof[n[3:]]) for i, n in enumerate(names) if n.startswith("dq_")]
        cl = [
            (i, WHEEL_JOINTS.index(n[: -len("_clearance")]))
            for i, n in enumerate(names)
            if n.endswith("_clearance")
        ]
        self._q_slots, self._q_adr = (np.array(x, dtype=int) for x in zip(*q, strict=True))
        self._dq_slots, self._dq_adr = (np.array(x, dtype=int) for x in zip(*dq, strict=True))
        self._cl_slots, self._cl_idx = (np.array(x, dtype=int) for x in zip(*cl, strict=True))
        self._named_slots = [
            (self.features[n], n)
            for n in (
                "base_roll",
                "base_pitch",
                "shovel_dx",
                "shovel_dy",
                "shovel_h",
                "obstacle_dx_front",
                "obstacle_dx_rear",
                "obstacle_dx_shovel",
                "goal_dx",
            )
        ]

    def joint_qpos(self, joint: str) -> float:
        return float(self.data.qpos[self._qpos[joint]])

    def joint_qvel(self, joint: str) -> float:
        return float(self.data.qvel[self._dof[joint]])

    def servo_target(self, joint: str) -> float:
        """The servo's current target pose (its integrated command), for arm and leg joints."""
        return float(self.data.act[self.model.actuator_actadr[self._actuator[joint]]])

    # ------------------------------------------------------------------ features
    @property
    def feature_bounds(self) -> dict[str, tuple[float, float]]:
        return {
            n: (float(a), float(b))
            for n, a, b in zip(self.feature_names, self._bounds_lo, self._bounds_hi, strict=True)
        }

    def surface_height(self, x: float, y: float, reach: float = 0.0) -> float:
        """Height of the support under (x, y): box top, slab top (0) or the floor below.

        ``reach``: half the width of what stands there (a tyre), which still rests on the
        slab while its centre is up to that far past the edge.
        """
        ob = self.config.obstacle
        x0, x1, half_w = self._slab
        if abs(y) > half_w + reach or not x0 <= x <= x1:
            return -FLOOR_DEPTH
        if ob.x <= x <= ob.x + ob.depth:
            return ob.height
        return 0.0

    def wheel_clearances(self) -> np.ndarray:
        """Lowest point of each wheel's tyre above the support under its hub (m)."""
        d = self.data
        out = np.empty(len(WHEEL_JOINTS))
        for i, body in enumerate(self.wheel_body_ids):
            centre = d.xpos[body]
            axis_z = d.xmat[body][7]  # z component of the wheel's spin axis (body y)
            lowest = (
                centre[2]
                - WHEEL_RADIUS * math.sqrt(max(0.0, 1 - axis_z**2))
                - WHEEL_HALF_WIDTH * abs(axis_z)
            )
            # a hub just past the slab's edge is still on the slab: 3 m readings (the floor)
            # from a wheel near the edge were out-of-distribution inputs to the options
            out[i] = lowest - self.surface_height(centre[0], centre[1], WHEEL_HALF_WIDTH)
        return out

    def tilt(self) -> float:
        """Angle between the chassis z axis and the vertical (rad)."""
        return math.acos(max(-1.0, min(1.0, float(self.data.xmat[self.chassis_id][8]))))

    def raw_features(self) -> np.ndarray:
        """The current state as raw named features (float64, SI units), observation order."""
        d = self.data
        qpos, qvel = d.qpos, d.qvel
        w, x, y, z = qpos[3:7]
        roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        pitch = -math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))  # > 0 nose up
        tip = d.site_xpos[self.shovel_tip_id]
        base = qpos[:3]
        ob_x = self.config.obstacle.x
        values: dict[str, float] = {
            "base_roll": roll,
            "base_pitch": pitch,
            "shovel_dx": tip[0] - base[0],
            "shovel_dy": tip[1] - base[1],
            "shovel_h": tip[2] - self.surface_height(tip[0], tip[1]),
            "obstacle_dx_front": ob_x - float(d.xpos[self._front_wheels, 0].mean()),
            "obstacle_dx_rear": ob_x - float(d.xpos[self._rear_wheels, 0].mean()),
            "obstacle_dx_shovel": ob_x - tip[0],
            "goal_dx": self.config.goal_x - base[0],
        }
        out = np.empty(len(self.feature_names))
        out[0:3] = qpos[:3]
        out[3:6] = qvel[:3]
        out[6:10] = qpos[3:7]
        out[10:13] = qvel[3:6]
        out[self._q_slots] = qpos[self._q_adr]
        out[self._dq_slots] = qvel[self._dq_adr]
        out[self._cl_slots] = self.wheel_clearances()[self._cl_idx]
        for i, name in self._named_slots:
            out[i] = values[name]
        return out

    def normalize(self, raw: np.ndarray) -> np.ndarray:
        """Raw features -> [-1, 1] (clipped), float32; works on (..., n_features) arrays."""
        scaled = (
            2.0 * (np.asarray(raw) - self._bounds_lo) / (self._bounds_hi - self._bounds_lo) - 1.0
        )
        return np.clip(scaled, -1.0, 1.0).astype(np.float32)

    def unnormalize(self, obs: np.ndarray) -> np.ndarray:
        """[-1, 1] observations -> raw features (float64); exact inside the bounds."""
        obs = np.asarray(obs, dtype=np.float64)
        return self._bounds_lo + (obs + 1.0) * 0.5 * (self._bounds_hi - self._bounds_lo)

    # ------------------------------------------------------------------ contacts
    def contacts(self) -> tuple[dict[str, bool], dict[str, bool], dict[str, bool]]:
        """Per-wheel ground contact, per-wheel any support contact, per-part obstacle contact."""
        d = self.data
        ground = {w: False for w in WHEEL_JOINTS}
        support = {w: False for w in WHEEL_JOINTS}
        obstacle = {p: False for p in CONTACT_PARTS}
        if d.ncon:
            pairs = d.contact.geom[: d.ncon]
            for g1, g2 in pairs:
                for robot, other in ((g1, g2), (g2, g1)):
                    if other == self.obstacle_geom and self._geom_part[robot] >= 0:
                        obstacle[CONTACT_PARTS[self._geom_part[robot]]] = True
                    wheel = self._wheel_geoms.get(int(robot))
                    if wheel is not None and self._geom_part[other] < 0:
                        support[wheel] = True
                        if other == self.slab_geom:
                            ground[wheel] = True
        return ground, support, obstacle

    # ------------------------------------------------------------------ gym API
    def set_external(self, joint: str, command: float) -> None:
        """Command in [-1, 1] for an externally driven joint, held until changed."""
        if joint not in self._external:
            raise KeyError(
                f"{joint!r} is not an external joint of this env "
                f"(external: {sorted(self._external)})"
            )
        self._external[joint] = float(np.clip(command, -1.0, 1.0))

    def get_state(self) -> np.ndarray:
        """The full MuJoCo integration state (time, qpos, qvel, act, ctrl, warm start...)."""
        state = np.empty(mujoco.mj_stateSize(self.model, STATE_SPEC))
        mujoco.mj_getState(self.model, self.data, state, STATE_SPEC)
        return state

    def set_state(self, state: np.ndarray) -> None:
        state = np.asarray(state, dtype=np.float64)
        expected = mujoco.mj_stateSize(self.model, STATE_SPEC)
        if state.shape != (expected,):
            raise ValueError(f"state has shape {state.shape}, this model needs ({expected},)")
        mujoco.mj_setState(self.model, self.data, state, STATE_SPEC)
        mujoco.mj_forward(self.model, self.data)

    def _initial_pose(self, offset: tuple[float, float, float]) -> None:
        d = self.data
        mujoco.mj_resetData(self.model, d)
        d.qpos[:] = self._qpos_rest
        dx, dy, dyaw = offset
        d.qpos[0] += dx
        d.qpos[1] += dy
        d.qpos[3:7] = [math.cos(dyaw / 2), 0.0, 0.0, math.sin(dyaw / 2)]
        d.act[self._servo_act_adr] = d.qpos[self._servo_qpos]
        d.ctrl[:] = 0.0
        mujoco.mj_forward(self.model, d)
        n_settle = round(self.config.settle_s / self.config.physics_dt)
        if n_settle:
            mujoco.mj_step(self.model, d, nstep=n_settle)
        d.time = 0.0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Options: ``state`` (a saved :meth:`get_state` array) or ``base_offset``
        (dx, dy, dyaw)."""
        super().reset(seed=seed)
        options = options or {}
        if options.get("state") is not None:
            self.set_state(options["state"])
        else:
            self._initial_pose(tuple(options.get("base_offset", (0.0, 0.0, 0.0))))
        for j in self._external:
            self._external[j] = 0.0
        self._reward.reset()
        self._steps = 0
        self._goal_steps = 0
        self._warnings = self._warning_count()
        obs = self.normalize(self.raw_features())
        self._last_obs = obs
        return obs, {"diverged": False}

    def _warning_count(self) -> int:
        # three counters cost a few us where summing all eight warning structs cost ~70 us
        warning = self.data.warning
        return sum(int(warning[i].number) for i in self._bad_state_warnings)

    def _diverged(self) -> bool:
        d = self.data
        if self._warning_count() > self._warnings:
            return True
        # NaN or inf anywhere makes the sums non-finite; the max catches finite blow-ups
        speed = float(np.abs(d.qvel).max())
        return (
            not (math.isfinite(float(d.qpos.sum())) and math.isfinite(speed))
            or speed > DIVERGED_SPEED
        )

    def apply_action(self, action: np.ndarray) -> np.ndarray:
        """Write one action into ``data.ctrl``; returns the clipped action used."""
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(-1), -1.0, 1.0)
        if a.shape != (len(self.controlled_joints),):
            raise ValueError(
                f"action has {a.size} values, this env controls "
                f"{len(self.controlled_joints)} joints"
            )
        if not np.isfinite(a).all():
            a = np.nan_to_num(a, nan=0.0)
        ctrl = self.data.ctrl
        ctrl[:] = 0.0
        ctrl[self._act_ids] = a * self._act_scale
        for j, command in self._external.items():
            ctrl[self._actuator[j]] = command * JOINT_SPECS[j].vmax
        return a

    def step(self, action):
        a = self.apply_action(action)
        mujoco.mj_step(self.model, self.data, nstep=self.config.substeps)
        self._steps += 1
        # is_success: whether the episode ended at the goal (SB3's Monitor, EvalCallback and
        # RL Zoo read it at the end of an episode); False on every other step
        info: dict[str, Any] = {"diverged": False, "step": self._steps, "is_success": False}
        truncated = self._steps >= self.config.max_steps
        if self._diverged():
            info.update(diverged=True, reason="diverged")
            return self._last_obs.copy(), 0.0, True, False, info

        raw = self.raw_features()
        obs = self.normalize(raw)
        self._last_obs = obs
        d = self.data
        com = d.subtree_com[self.chassis_id]
        goal_distance = math.hypot(com[0] - self.config.goal_x, com[1])
        tilt = self.tilt()
        reward, terms, weights = self._reward(
            goal_distance,
            tilt,
            a,
            d.qvel[self._act_dofs],
            float(d.subtree_linvel[self.chassis_id][2]),
        )
        ground, support, obstacle = self.contacts()
        struck = self._struck(obstacle)
        reason = self._termination(raw, tilt, struck)
        if reason == "collision":
            info["struck_parts"] = struck
        info.update(
            reward_terms=terms,
            reward_weights=weights,
            goal_distance=goal_distance,
            tilt_deg=math.degrees(tilt),
            wheel_ground_contact=ground,
            wheel_contact=support,
            obstacle_contact=obstacle,
        )
        terminated = reason is not None
        if terminated:
            info["reason"] = reason
            info["is_success"] = reason == "goal"
        elif truncated:
            info["reason"] = "time_limit"
        return obs, reward, terminated, truncated, info

    def _struck(self, obstacle: dict[str, bool]) -> list[str]:
        """The part groups touching the box that may not (not in ``collision_allowed``)."""
        return [p for p, hit in obstacle.items() if hit and p in self._forbidden_parts]

    def _termination(self, raw: np.ndarray, tilt: float, struck: list[str]) -> str | None:
        f = self.features
        x, y, z = raw[f["base_x"]], raw[f["base_y"]], raw[f["base_z"]]
        x0, x1, half_w = self._slab
        if abs(y) > half_w or not x0 <= x <= x1 or z < 0.0:
            return "fell"
        if math.degrees(tilt) > self.config.max_tilt_deg:
            return "tipped"
        if struck:
            return "collision"
        dist = math.hypot(x - self.config.goal_x, y)
        speed = math.hypot(raw[f["base_vx"]], raw[f["base_vy"]])
        max_speed = self.config.goal_max_speed
        if dist < self.config.goal_radius and (max_speed is None or speed < max_speed):
            self._goal_steps += 1
            if self._goal_steps * self.config.control_dt >= self.config.goal_hold_s - 1e-9:
                return "goal"
        else:
            self._goal_steps = 0
        return None

    # ------------------------------------------------------------------ rendering
    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return self.render_frame()

    def render_frame(self, camera: str | None = None) -> np.ndarray:
        """An RGB frame (H, W, 3) uint8 from a named camera, whatever the render_mode."""
        if self._renderer is None:
            ensure_headless_renderer()
            self.model.vis.quality.offsamples = 0
            self.model.vis.quality.shadowsize = SHADOW_MAP_PX
            self._renderer = mujoco.Renderer(self.model, self.render_height, self.render_width)
            flags = self._renderer.scene.flags
            flags[mujoco.mjtRndFlag.mjRND_SHADOW] = not self.render_fast
            flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        self._renderer.update_scene(self.data, camera=camera or self.camera)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
