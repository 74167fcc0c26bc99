"""A trained policy read from ONNX (onnxruntime, one thread) behind the one Controller interface.

Inference runs every control period, so `act` allocates nothing for onnxruntime: the session
is sequential on one thread, its input and output are bound once (io_binding) to arrays this
object owns, and the remap weight is computed from constants bound at load.

The exported graph (training/export) maps the raw observation "obs" float32 [batch, obs_dim]
to "action" float32 [batch, C] in [-1, 1] and carries metadata: "pentabot.scenario",
"pentabot.obs_layout_version", "pentabot.control_period_s", "pentabot.remap" ("1"/"0"),
"pentabot.n_coils". A policy is refused, with a message naming both sides, when its rig,
observation layout, coil count or control period differs from the scenario it is asked to run
(a payload alone does not change the rig: the 2D policy runs the transport scenario, as in the
paper). If it was trained with action remapping, the same remapping (pentabot.model.remap) is
applied here, so the returned duty is what the coils get. A policy whose metadata carries
"pentabot.load_adapt" runs with that adaptive load gain (load_adapt.py) on its duty; one whose
metadata carries "pentabot.estimator" ("tracker" / "raw") is fed by that estimator in the bench
and on the host (`trained_estimator`, read by pentabot.model.estimator.make_tracker).

Observation layouts: every version in pentabot.model.observation.SUPPORTED_VERSIONS loads. The
bench and the host hand over the version-1 observation; a version-2 policy extends it here
with its own ObservationExtension (integral of the error, average action), reset by `reset()`,
so the callers need not know which version a policy uses.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from pentabot.config import check_input_file
from pentabot.errors import ConfigError, PentabotError
from pentabot.model.controller import ControlInput
from pentabot.model.controllers.load_adapt import LoadAdapter, LoadAdaptSettings
from pentabot.model.scenario import same_timing

# The policy file format, shared with the exporter (pentabot.training.export): the graph's
# input and output names and the metadata keys every policy must carry.
INPUT_NAME = "obs"
OUTPUT_NAME = "action"
REQUIRED_METADATA = (
    "pentabot.scenario",
    "pentabot.obs_layout_version",
    "pentabot.control_period_s",
    "pentabot.remap",
    "pentabot.n_coils",
)
# Optional: the adaptive load gain (load_adapt.py) the policy runs with, as LoadAdaptSettings.to_text().
LOAD_ADAPT_KEY = "pentabot.load_adapt"
# Optional: the estimator the training envs observed through ("tracker" / "raw",
# pentabot.model.estimator.ESTIMATORS); the bench and the host feed the policy through the same one.
# Policies exported before the key existed follow the scenario's camera.tracker setting.
ESTIMATOR_KEY = "pentabot.estimator"


def _same_rig(a, b) -> bool:
    """Whether two scenarios share the coil geometry a policy's actions depend on."""
    if a.dim != b.dim or len(a.polarity) != len(b.polarity):
        return False
    return bool(
        np.allclose(a.coil_centers_m, b.coil_centers_m, atol=1e-6)
        and np.allclose(a.coil_axes, b.coil_axes, atol=1e-6)
        and np.array_equal(np.sign(a.polarity), np.sign(b.polarity))
    )


class OnnxPolicy:
    """Controller that runs an exported policy on the ObservationBuilder's observation."""

    def __init__(self, path: str | Path, scenario) -> None:
        import onnxruntime as ort

        from pentabot.model import observation, remap
        from pentabot.model.scenario import load_scenario

        self.path = check_input_file(path, "policy file", "export one with `pentabot export RUN --out X.onnx`")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        # one thread: nothing to hand work to, so no thread may spin waiting for it
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
        try:
            self._session = ort.InferenceSession(str(self.path), sess_options=opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own types for a corrupt file
            raise ConfigError(f"{self.path}: not a readable ONNX model: {exc}") from None
        meta = dict(self._session.get_modelmeta().custom_metadata_map)
        where = f"policy {self.path.name}"
        missing = [k for k in REQUIRED_METADATA if k not in meta]
        if missing:
            raise ConfigError(
                f"{where} lacks metadata {', '.join(missing)}: export it with `pentabot export` so its scenario and "
                "layout are known"
            )
        self.metadata = meta
        self.scenario = scenario
        self.trained_scenario = meta["pentabot.scenario"]
        if self.trained_scenario != scenario.name:
            try:
                trained = load_scenario(self.trained_scenario)
            except PentabotError:
                trained = None
            if trained is None or not _same_rig(trained, scenario):
                raise ConfigError(
                    f"{where} was trained for scenario '{self.trained_scenario}', which is another rig than "
                    f"scenario '{scenario.name}': use a policy trained for '{scenario.name}'"
                )
        try:
            version = int(meta["pentabot.obs_layout_version"])
            n_coils = int(meta["pentabot.n_coils"])
            period_s = float(meta["pentabot.control_period_s"])
        except ValueError:
            raise ConfigError(f"{where} has malformed metadata {meta!r}") from None
        if version not in observation.SUPPORTED_VERSIONS:
            raise ConfigError(
                f"{where} uses observation layout version {version}, this build reads versions "
                f"{', '.join(map(str, observation.SUPPORTED_VERSIONS))}: "
                "use a newer pentabot or retrain the policy"
            )
        self.obs_version = version
        n_scn = len(scenario.polarity)
        if n_coils != n_scn:
            raise ConfigError(f"{where} drives {n_coils} coils, scenario '{scenario.name}' has {n_scn}")
        if not same_timing(period_s, scenario.control_period_s):
            raise ConfigError(
                f"{where} was trained with a control period of {period_s} s, scenario '{scenario.name}' "
                f"runs at {scenario.control_period_s} s"
            )
        if meta["pentabot.remap"] not in ("0", "1"):
            raise ConfigError(f"{where}: metadata pentabot.remap must be '0' or '1', got {meta['pentabot.remap']!r}")
        self.remap = meta["pentabot.remap"] == "1"
        try:
            adapt = LoadAdaptSettings.from_text(meta[LOAD_ADAPT_KEY]) if LOAD_ADAPT_KEY in meta else LoadAdaptSettings()
        except ValueError as exc:
            raise ConfigError(f"{where}: metadata {LOAD_ADAPT_KEY}: {exc}") from None
        self.adapter = LoadAdapter(adapt, scenario.control_period_s)
        from pentabot.model.estimator import ESTIMATORS

        # read by pentabot.model.estimator.make_tracker (bench, host): None = the scenario's setting
        self.trained_estimator: str | None = meta.get(ESTIMATOR_KEY)
        if self.trained_estimator is not None and self.trained_estimator not in ESTIMATORS:
            raise ConfigError(f"{where}: metadata {ESTIMATOR_KEY} must be one of {', '.join(ESTIMATORS)}, "
                              f"got {self.trained_estimator!r}")
        self._remap_weights = remap.RemapWeights(scenario)
        inputs = {i.name: i for i in self._session.get_inputs()}
        outputs = [o.name for o in self._session.get_outputs()]
        if INPUT_NAME not in inputs or OUTPUT_NAME not in outputs:
            raise ConfigError(
                f"{where} must have input 'obs' and output 'action', has inputs {list(inputs)} and outputs {outputs}"
            )
        self._observation = observation.PolicyObservation(scenario, version)
        self.obs_dim = self._observation.obs_dim
        shape = inputs[INPUT_NAME].shape
        if len(shape) != 2 or (isinstance(shape[1], int) and shape[1] != self.obs_dim):
            raise ConfigError(f"{where} takes observations of shape {shape}, scenario '{scenario.name}' gives "
                              f"[batch, {self.obs_dim}]")
        out_shape = next(o.shape for o in self._session.get_outputs() if o.name == OUTPUT_NAME)
        width = out_shape[-1] if out_shape and isinstance(out_shape[-1], int) else None
        if width is None:  # a dynamic output shape: ask the graph once
            try:
                probe = self._session.run([OUTPUT_NAME], {INPUT_NAME: np.zeros((1, self.obs_dim), np.float32)})[0]
            except Exception as exc:
                raise ConfigError(f"{where}: cannot run on a [1, {self.obs_dim}] observation: {exc}") from None
            width = int(np.asarray(probe).size)
        if width != n_scn:
            raise ConfigError(f"{where} outputs {width} values per step but its metadata pentabot.n_coils says "
                              f"{n_coils} (scenario '{scenario.name}' has {n_scn} coils): the file is inconsistent; "
                              "re-export it with `pentabot export`")
        self.name = f"onnx:{self.path.name}"
        # The policy's own output before remapping: the observation's "previous action".
        # Overwritten in place by the next act() (pentabot.model.controller.previous_action copies it).
        self.last_action = np.zeros(n_scn, np.float32)
        self._weight = np.ones(n_scn)
        self._obs = np.zeros((1, self.obs_dim), np.float32)
        self._out = np.zeros((1, n_scn), np.float32)
        self._obs_row, self._out_row = self._obs[0], self._out[0]   # views of the bound buffers
        # act()'s tests, decided once: a version-1 policy is handed its own observation as is
        self._direct, self._obs_shape = self.obs_version == 1, self._obs_row.shape
        self._adapt = self.adapter.settings.enabled
        self._binding = self._session.io_binding()
        self._binding.bind_input(INPUT_NAME, "cpu", 0, np.float32, list(self._obs.shape), self._obs.ctypes.data)
        self._binding.bind_output(OUTPUT_NAME, "cpu", 0, np.float32, list(self._out.shape), self._out.ctypes.data)
        try:
            self._session.run_with_iobinding(self._binding)  # checks the output shape, and warms up
        except Exception as exc:
            raise PentabotError(f"{where} does not map [1, {self.obs_dim}] observations to [1, {n_scn}] actions: "
                                f"{exc}") from None
        # act()'s call: the compiled session's own run_with_iobinding where this onnxruntime has
        # it (its Python wrapper adds a layer of calls, every cycle), else the public one
        # (called as self._run(*self._run_args): no lambda frame in between, every cycle)
        inner, iob = getattr(self._session, "_sess", None), getattr(self._binding, "_iobinding", None)
        run = getattr(inner, "run_with_iobinding", None)
        if callable(run) and iob is not None:
            self._run, self._run_args = run, (iob, None)
        else:
            self._run, self._run_args = self._session.run_with_iobinding, (self._binding,)
        self._run(*self._run_args)

    def reset(self) -> None:
        self.last_action[:] = 0.0
        self._observation.reset()
        self.adapter.reset()

    def handover(self, pos_m: np.ndarray, current_a: np.ndarray) -> None:
        """Take over a ball held at `pos_m` by `current_a` (bumpless): the load gain (when the policy
        has one) starts at the force those currents give on the policy's rig over the bare ball's
        weight there (LoadAdapter.handover_at)."""
        self.adapter.handover_at(pos_m, current_a, self.scenario)

    def act(self, inp: ControlInput) -> np.ndarray:
        obs = inp.obs
        if self._direct and type(obs) is np.ndarray and obs.shape == self._obs_shape:
            self._obs_row[:] = obs   # already this policy's layout: straight into the bound input (float32)
        else:
            try:   # a version-1 observation extended to the policy's layout, into the bound input
                self._observation.into(obs, self._obs_row)
            except ValueError as exc:
                raise PentabotError(f"{self.name}: {exc}") from None
        self._run(*self._run_args)
        # plain floats from here on: for a handful of values numpy's per-call cost is most of it
        raw = self._out_row.tolist()
        if not all(map(math.isfinite, raw)):
            raise PentabotError(f"{self.name} returned a non-finite action {raw}: coils off")
        if max(raw) > 1.0 or min(raw) < -1.0:   # exported graphs clip; a foreign one may not
            raw = [-1.0 if a < -1.0 else 1.0 if a > 1.0 else a for a in raw]
        self.last_action[:] = raw   # float32 values clipped: exactly representable
        duty = raw
        if self.remap:
            # the policy's metadata decides, not the scenario's remap setting: it was trained that way
            pos = inp.pos_m
            w = self._remap_weights.weights_of(pos.tolist() if isinstance(pos, np.ndarray)
                                               else np.asarray(pos, float).tolist())
            duty = [a * wi for a, wi in zip(duty, w, strict=True)]
        if self._adapt:
            scale = self.adapter.update(inp.target_m, inp.pos_m, inp.vel_m_s)
            # LoadAdapter.apply, clip(duty * s, -1, 1), in floats (the values are finite: checked above)
            duty = [-1.0 if d < -1.0 else 1.0 if d > 1.0 else d for d in [d * scale for d in duty]]
        return np.array(duty)
