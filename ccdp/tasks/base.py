"""The batched MuJoCo task environment that every ccdp task derives from.

A task is a TorchRL :class:`~torchrl.envs.EnvBase` over B independent MuJoCo
scenes stepped in one process (one ``MjModel`` copy and one ``MjData`` per
scene, so hidden parameters may change the model itself: a button's position,
a door's free joint).

One env step executes one action chunk of ``p`` waypoints (the policy predicts
``L`` and the env executes the first ``p``) through the task's controller and
physics substeps, then asks the task what the physical state means:

- ``success``: the task is solved (the episode terminates);
- ``failure``: the attempt that just ended failed (the robot then returns to
  its rest pose and the episode goes on until the attempt budget is spent);
- ``final_state``: the state the attempt reached (a key-feature source);
- optional ``implicit_ok``: whether this attempt respected the task's implicit
  objective.

Subclasses implement the per-scene hooks below (``sample_scenario``,
``apply_scenario``, ``observe``, ``execute``, ``outcome``, ``demonstrate``);
the base class owns specs, seeding, partial resets, attempt counting and the
history buffer h_t^H = [a_{t-H:t-1}, x_{t-H:t-1}].

Scenario streams. The hidden scenario of episode *e* is a pure function of
(task, split, seed, e): at each reset, scene ``i`` starts the next episode of
its own sequence (``first_episode + i``, then ``+ B`` at every later reset)
and draws it from its own generator ``self.rngs[i]``, seeded from
``scenario_seed(task, split, seed, e)``. The scripted demonstrator's own
randomness (jitter) draws from the same per-scene generator, so demonstrations
and evaluation do not depend on the batch size. The splits ``demo``, ``val`` and
``test`` are separate streams. Every reset records the scenario it drew in
``scenario_log[e]``; observations carry the episode id under ``keys.EPISODE``
so a policy can seed per-episode noise.
"""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Any, Callable, ClassVar

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import EnvBase

from ccdp import keys
from ccdp.experts.key_encoder import ENCODER_DEFAULTS, LEARNED
from ccdp.tasks.outcome import Demonstration, Outcome  # noqa: F401  (re-exported: tasks import them from here)
from ccdp.tasks.scenarios import SPLITS, scenario_seed  # noqa: F401  (SPLITS re-exported)
from ccdp.tasks.specs import task_specs

import mujoco  # noqa: E402  (ccdp/__init__.py sets MUJOCO_GL=egl before any mujoco import)

ASSETS = Path(__file__).parent / "assets"
FRAME_RATE = 30.0  # frames per second of simulated time while a frame hook is set (videos)


class TaskEnv(EnvBase):
    """Base class of ccdp's MuJoCo tasks (see the module docstring).

    Class attributes a task sets:
        name, asset (MJCF file in ``ccdp/tasks/assets``), action_dim, obs_dim,
        final_state_dim, action_low / action_high (per action dimension),
        default_history / default_predict / default_execute (H, L, p),
        default_budget (attempts per episode), num_modes (demonstrator mode
        labels, 0 if none), num_primitives (0 if none), has_implicit_objective,
        implicit_scope ("attempt": the rate is over the attempts that count;
        "episode": an episode counts as respecting the objective when every
        counting attempt of it did), num_subgoals (1 for a single-goal task),
        memory_records ("failure": the failure memory records failed
        attempts; "subgoal": it records the attempts that reached a sub-goal,
        e.g. a filled cup to avoid afterwards).

    Optional models of the task, as static methods (they make a key feature computable from an action
    chunk alone, e.g. for ``candidates.reject``; see :meth:`chunk_features`): ``classify_primitive(chunk)``
    -> the primitive's label, ``predict_final_state(chunks [..., L, d_a])`` -> the final state [..., d_f]
    the chunks would reach. Each is tested against the executed physics in the task's tests.
    """

    name: ClassVar[str] = ""
    asset: ClassVar[str] = ""
    action_dim: ClassVar[int]
    obs_dim: ClassVar[int]
    final_state_dim: ClassVar[int] = 0  # 0: the task reports no final state (key feature: action or learned)
    action_low: ClassVar[tuple[float, ...]]
    action_high: ClassVar[tuple[float, ...]]
    default_history: ClassVar[int] = 0
    default_predict: ClassVar[int] = 1
    default_execute: ClassVar[int] = 1
    default_budget: ClassVar[int] = 5
    num_modes: ClassVar[int] = 0
    num_primitives: ClassVar[int] = 0
    has_implicit_objective: ClassVar[bool] = False
    implicit_scope: ClassVar[str] = "attempt"
    num_subgoals: ClassVar[int] = 1
    memory_records: ClassVar[str] = "failure"
    demo_args: ClassVar[dict] = {}  # task_args under which the demonstrator records
    # task_args a recipe may give, name -> (type, low, high) (None: unbounded); those of configure's signature
    # not listed here are declared by their default's type (see declared_options)
    task_options: ClassVar[dict[str, tuple[type, Any, Any]]] = {}
    substeps: ClassVar[int] = 100  # physics steps per waypoint of the default controller

    @classmethod
    def declared_options(cls) -> dict[str, tuple[type, Any, Any]]:
        """The keyword arguments :meth:`configure` takes, name -> (type, low, high), checked by recipe
        validation: :attr:`task_options`, over the parameters of ``configure``'s signature (typed by their
        defaults: bool, int, float or str; ``object``, any value, for one without a usable default)."""
        options: dict[str, tuple[type, Any, Any]] = {}
        for parameter in list(inspect.signature(cls.configure).parameters.values())[1:]:
            if parameter.kind not in (parameter.POSITIONAL_OR_KEYWORD, parameter.KEYWORD_ONLY):
                continue
            default = parameter.default
            kind = type(default) if isinstance(default, (bool, int, float, str)) else object
            options[parameter.name] = (kind, None, None)
        return {**options, **cls.task_options}

    @classmethod
    def chunk_features(cls) -> tuple[str, ...]:
        """The key features an action chunk determines alone: the chunk itself, its learned code (a run's key
        encoder, :mod:`ccdp.experts.key_encoder`), and those the task models."""
        models = {"primitive": "classify_primitive", "final_state": "predict_final_state"}
        return ("action", LEARNED, *(name for name, model in models.items() if hasattr(cls, model)))

    def __init__(
        self,
        batch_size: int = 1,
        seed: int = 0,
        *,
        split: str = "test",
        first_episode: int = 0,
        history: int | None = None,
        predict: int | None = None,
        execute: int | None = None,
        max_attempts: int | None = None,
        episodes_per_scene: int | None = None,
        device: str = "cpu",
        **task_args: Any,
    ):
        super().__init__(batch_size=torch.Size([batch_size]), device=device)
        self.history_len = self.default_history if history is None else int(history)
        self.predict_len = self.default_predict if predict is None else int(predict)
        self.execute_len = self.default_execute if execute is None else int(execute)
        self.max_attempts = self.default_budget if max_attempts is None else int(max_attempts)
        if not 1 <= self.execute_len <= self.predict_len:
            raise ValueError(f"need 1 <= execute ({self.execute_len}) <= predict ({self.predict_len})")
        self.task_args = task_args
        self.configure(**task_args)
        scenario_seed(self.name, split, 0, 0)  # validates the split
        self.split = split
        self.first_episode = int(first_episode)
        # A scene that has played this many episodes idles: its resets and steps no longer run the physics or
        # draw a scenario, and each step reports done (an evaluation reads each scene's first episode only, while
        # a collector steps every scene until it has its frames). None: every reset starts the next episode.
        self.episodes_per_scene = None if episodes_per_scene is None else int(episodes_per_scene)
        self._played = np.zeros(batch_size, dtype=np.int64)
        self._idle = np.zeros(batch_size, dtype=bool)

        self.models, self.datas = self._make_scenes(batch_size)
        self.scenarios: list[Any] = [None] * batch_size
        # Videos: a frame hook, called with a scene index every ``frame_every`` physics substeps of that scene
        # and once after every kinematic move; None (the default) costs one attribute check per physics call.
        self.frame_hook: Callable[[int], None] | None = None
        self.frame_every = self.frame_interval(FRAME_RATE)
        self._frame_phase = np.zeros(batch_size, dtype=np.int64)  # substeps since the last frame, per scene
        self.scenario_log: dict[int, Any] = {}
        self.episodes = np.zeros(batch_size, dtype=np.int64)  # the episode each scene is in
        self.rngs: list[np.random.Generator] = [np.random.default_rng(0)] * batch_size
        self._attempts = np.zeros(batch_size, dtype=np.int64)
        self._subgoals = np.zeros(batch_size, dtype=np.int64)
        self._hist_actions = np.zeros((batch_size, self.history_len, self.action_dim))
        self._hist_states = np.zeros((batch_size, self.history_len, self.obs_dim))
        self._make_specs()
        self._set_seed(seed)

    # ------------------------------------------------------------------ hooks
    def _make_scenes(self, batch_size: int) -> tuple[list, list]:
        """One ``MjModel`` and one ``MjData`` per scene, from the task's MJCF asset. A task whose scenes come
        from elsewhere (a gymnasium env: :class:`ccdp.tasks.gym_task.GymTask`) overrides this."""
        base_model = mujoco.MjModel.from_xml_path(str(ASSETS / self.asset))
        models = [_copy_model(base_model) for _ in range(batch_size)]
        return models, [mujoco.MjData(m) for m in models]

    def frame_interval(self, fps: float) -> int:
        """Physics substeps between two video frames at ``fps`` frames per simulated second."""
        return max(1, round(1.0 / (float(fps) * self.models[0].opt.timestep)))

    def _reset_scene(self, i: int, scenario: Any) -> None:
        """Start scene ``i``'s episode in ``scenario``: fresh physics, the scenario written, derived quantities
        computed."""
        mujoco.mj_resetData(self.models[i], self.datas[i])
        self.apply_scenario(i, scenario)
        mujoco.mj_forward(self.models[i], self.datas[i])

    def configure(self, **task_args: Any) -> None:
        """Task-specific keyword arguments (``task_args`` of a recipe)."""
        if task_args:
            raise TypeError(f"{self.name} takes no task arguments, got {sorted(task_args)}")

    def sample_scenario(self, rng: np.random.Generator) -> Any:
        """Draw the hidden parameters of one scenario."""
        raise NotImplementedError

    def apply_scenario(self, i: int, scenario: Any) -> None:
        """Write a scenario into scene ``i`` (model and data) and put the robot at rest."""
        raise NotImplementedError

    def observe(self, i: int) -> np.ndarray:
        """The observable state x_t of scene ``i`` [obs_dim] (no hidden parameters)."""
        raise NotImplementedError

    def execute(self, i: int, chunk: np.ndarray) -> np.ndarray:
        """Track the waypoints ``chunk`` [p, d_a] in scene ``i``; return the state after each [p, obs_dim].

        The default controller makes each waypoint the position actuators' target (``ctrl``) for
        ``substeps`` physics steps; tasks with another controller override this.
        """
        states = []
        for target in chunk:
            self.datas[i].ctrl[:] = target
            self.physics_step(i, self.substeps)
            states.append(self.observe(i))
        return np.stack(states)

    def physics_step(self, i: int, n: int = 1) -> None:
        """Advance scene ``i``'s physics ``n`` substeps with its current controls.

        Without a frame hook this is one ``mj_step(..., nstep=n)``. With one, the substeps run in pieces
        and the hook is called every ``frame_every`` substeps of the scene (counted across calls, so
        frames are evenly spaced in simulated time); splitting ``nstep`` does not change the physics.
        """
        hook = self.frame_hook
        if hook is None:
            mujoco.mj_step(self.models[i], self.datas[i], nstep=n)
            return
        model, data, every = self.models[i], self.datas[i], self.frame_every
        phase = int(self._frame_phase[i])
        while n > 0:
            k = min(n, every - phase)
            mujoco.mj_step(model, data, nstep=k)
            n -= k
            phase += k
            if phase >= every:
                phase = 0
                hook(i)
        self._frame_phase[i] = phase

    def frame(self, i: int) -> None:
        """Call the frame hook for scene ``i`` (after a kinematic move: bodies placed directly); no-op without one.

        The hook must not change the scene's ``MjData`` (ccdp.evaluate.video renders from a copy), and it may be
        called before derived quantities (``xpos``) are up to date with ``qpos`` / ``mocap_pos``.
        """
        hook = self.frame_hook
        if hook is not None:
            hook(i)

    def outcome(self, i: int) -> Outcome:
        """Read the physical state of scene ``i`` after a chunk."""
        raise NotImplementedError

    def begin_attempt(self, i: int) -> None:
        """Return the robot of scene ``i`` to its rest pose after an attempt that ended without solving the task
        (a failure, or a reached sub-goal of a multi-goal task), before the next attempt."""

    def rest_action(self, i: int) -> np.ndarray:
        """The action that holds scene ``i``'s robot where it is (fills the history at reset)."""
        return np.zeros(self.action_dim)

    def demonstrate(self, i: int, predict: int) -> Demonstration:
        """The scripted demonstrator: a successful chunk of ``predict`` waypoints, seeing the hidden scenario."""
        raise NotImplementedError

    # -------------------------------------------------------------- sizes
    @property
    def history_dim(self) -> int:
        return self.history_len * (self.action_dim + self.obs_dim)

    @classmethod
    def condition_dims(cls, history: int, predict: int) -> dict[str, int]:
        """Flat dims of the conditions this task provides for a horizon (H, L)."""
        dims = {"observation": cls.obs_dim}
        if history > 0:
            dims["history"] = history * (cls.action_dim + cls.obs_dim)
        if cls.num_modes:
            dims["region"] = cls.num_modes
        return dims

    @classmethod
    def key_feature_dims(cls, predict: int) -> dict[str, int]:
        """Flat dims of the failure key features z(.) this task supports."""
        dims = {"action": predict * cls.action_dim, LEARNED: ENCODER_DEFAULTS["dim"]}
        if cls.final_state_dim:
            dims["final_state"] = cls.final_state_dim
        if cls.num_primitives:
            dims["primitive"] = cls.num_primitives
        if cls.num_modes:
            dims["region"] = cls.num_modes
        return dims

    # -------------------------------------------------------------- specs
    def _make_specs(self) -> None:
        self.observation_spec, self.action_spec, self.reward_spec, self.done_spec = task_specs(self)

    # ---------------------------------------------------------- torchrl API
    def _set_seed(self, seed: int | None) -> None:
        """Restart every scene's episode sequence under ``seed`` (the next reset starts episode first_episode + i)."""
        self.seed = 0 if seed is None else int(seed)
        B = self.batch_size[0]
        self._next_episode = self.first_episode + np.arange(B, dtype=np.int64)

    def scenario_record(self, scenario: Any) -> dict[str, np.ndarray]:
        """The hidden parameters of a scenario as flat float arrays (results JSON, the demos' ``scenario``)."""
        return {k: np.atleast_1d(np.asarray(v, dtype=np.float64)).reshape(-1) for k, v in sorted(scenario.items())}

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        B = self.batch_size[0]
        mask = np.ones(B, dtype=bool)
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict["_reset"].reshape(B).cpu().numpy().astype(bool)
        for i in np.flatnonzero(mask):
            if self.episodes_per_scene is not None and self._played[i] >= self.episodes_per_scene:
                self._idle[i] = True
                continue
            self._played[i] += 1
            episode = int(self._next_episode[i])
            self._next_episode[i] += B
            self.episodes[i] = episode
            self.rngs[i] = np.random.default_rng(scenario_seed(self.name, self.split, self.seed, episode))
            self.scenarios[i] = self.sample_scenario(self.rngs[i])
            self.scenario_log[episode] = self.scenarios[i]
            hook, self.frame_hook = self.frame_hook, None  # no frames of a scene half set up
            try:
                self._reset_scene(i, self.scenarios[i])
            finally:
                self.frame_hook = hook
            self.frame(i)  # the scene as the episode starts
            self._attempts[i] = 0
            self._subgoals[i] = 0
            self._hist_actions[i] = self.rest_action(i)
            self._hist_states[i] = self.observe(i)
        zeros = torch.zeros(B, 1, dtype=torch.bool)
        out = self._observation_td(final_states=np.stack([self._final_state_at_rest(i) for i in range(B)]))
        out.update({keys.SUCCESS: zeros, keys.FAILURE: zeros.clone(), keys.IMPLICIT_OK: ~zeros,
                    keys.IMPLICIT_COUNTS: zeros.clone(), keys.SUBGOAL_REACHED: zeros.clone(),
                    "done": zeros.clone(), "terminated": zeros.clone(), "truncated": zeros.clone()})
        if self.num_primitives:
            out[keys.PRIMITIVE] = torch.zeros(B, self.num_primitives)
        return out

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        B = self.batch_size[0]
        actions = tensordict[keys.ACTION].detach().cpu().numpy().astype(np.float64)
        actions = np.clip(actions, self.action_low, self.action_high)
        success = np.zeros(B, dtype=bool)
        failure = np.zeros(B, dtype=bool)
        implicit = np.ones(B, dtype=bool)
        counts = np.zeros(B, dtype=bool)
        subgoal = np.zeros(B, dtype=bool)
        final = np.zeros((B, self.final_state_dim))
        primitive = np.zeros((B, max(self.num_primitives, 1)))
        for i in range(B):
            if self._idle[i]:
                continue
            states = self.execute(i, actions[i])
            self._push_history(i, actions[i], states)
            result = self.outcome(i)
            success[i], failure[i], subgoal[i] = result.success, result.failure, result.subgoal_reached
            counts[i] = result.attempt_over and result.implicit_ok is not None
            implicit[i] = bool(result.implicit_ok) if counts[i] else True
            self._subgoals[i] += int(result.subgoal_reached)
            final[i] = result.final_state
            if result.primitive is not None:
                primitive[i, result.primitive] = 1.0
            if result.attempt_over:
                self._attempts[i] += 1
            if result.attempt_over and not result.success and self._attempts[i] < self.max_attempts:
                self.begin_attempt(i)  # after a failure or a reached sub-goal, the next attempt starts at rest
        truncated = (~success & (self._attempts >= self.max_attempts)) | self._idle
        col = lambda a: torch.as_tensor(a, dtype=torch.bool).reshape(B, 1)  # noqa: E731
        out = self._observation_td(final_states=final)
        out.update({
            keys.SUCCESS: col(success),
            keys.FAILURE: col(failure),
            keys.IMPLICIT_OK: col(implicit),
            keys.IMPLICIT_COUNTS: col(counts),
            keys.SUBGOAL_REACHED: col(subgoal),
            "reward": torch.as_tensor(success, dtype=torch.float32).reshape(B, 1),
            "terminated": col(success),
            "truncated": col(truncated),
            "done": col(success | truncated),
        })
        if self.num_primitives:
            out[keys.PRIMITIVE] = torch.as_tensor(primitive, dtype=torch.float32)
        return out

    # ------------------------------------------------------------ helpers
    def _final_state_at_rest(self, i: int) -> np.ndarray:
        return np.zeros(self.final_state_dim)

    def _push_history(self, i: int, chunk: np.ndarray, states: np.ndarray) -> None:
        H = self.history_len
        if H == 0:
            return
        self._hist_actions[i] = np.concatenate([self._hist_actions[i], chunk])[-H:]
        self._hist_states[i] = np.concatenate([self._hist_states[i], states])[-H:]

    def history(self, i: int) -> np.ndarray:
        """h_t^H of scene ``i``, flattened as [a_{t-H:t-1}, x_{t-H:t-1}]."""
        return np.concatenate([self._hist_actions[i].reshape(-1), self._hist_states[i].reshape(-1)])

    def _observation_td(self, final_states: np.ndarray) -> TensorDict:
        B = self.batch_size[0]
        f32 = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float32)  # noqa: E731
        out = TensorDict({
            keys.OBSERVATION: f32(np.stack([self.observe(i) for i in range(B)])),
            keys.ATTEMPT: torch.as_tensor(self._attempts.copy(), dtype=torch.long).reshape(B, 1),
            keys.EPISODE: torch.as_tensor(self.episodes.copy(), dtype=torch.long).reshape(B, 1),
            keys.SUBGOALS: torch.as_tensor(self._subgoals.copy(), dtype=torch.long).reshape(B, 1),
            keys.FINAL_STATE: f32(final_states),
        }, batch_size=self.batch_size)
        if self.history_len:
            out[keys.HISTORY] = f32(np.stack([self.history(i) for i in range(B)]))
        return out

    # ------------------------------------------------------------ viewing
    def render(self, i: int = 0, width: int = 480, height: int = 360, camera: str | int = -1) -> np.ndarray:
        """An RGB picture [H, W, 3] of scene ``i`` (headless: ``MUJOCO_GL=egl``)."""
        with mujoco.Renderer(self.models[i], height=height, width=width) as renderer:
            renderer.update_scene(self.datas[i], camera=camera)
            return renderer.render()


def _copy_model(model: "mujoco.MjModel") -> "mujoco.MjModel":
    import copy

    return copy.deepcopy(model)


def settle(model: "mujoco.MjModel", data: "mujoco.MjData", steps: int) -> None:
    """Advance the physics ``steps`` substeps with the current controls (no frame hook: tasks use
    :meth:`TaskEnv.physics_step`)."""
    mujoco.mj_step(model, data, nstep=steps)
