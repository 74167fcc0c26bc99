"""A trained policy read from ONNX (onnxruntime, one thread) behind the one Controller interface.

The exported graph (training/export) maps the raw observation "obs" float32 [batch, obs_dim]
to "action" float32 [batch, C] in [-1, 1] and carries metadata: "pentabot.scenario",
"pentabot.obs_layout_version", "pentabot.control_period_s", "pentabot.remap" ("1"/"0"),
"pentabot.n_coils". A policy is refused, with a message naming both sides, when its rig,
observation layout, coil count or control period differs from the scenario it is asked to run
(a payload alone does not change the rig: the 2D policy runs the transport scenario, as in the
paper). If it was trained with action remapping, the same remapping (pentabot.model.remap) is
applied here, so the returned duty is what the coils get.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pentabot.config import check_input_file
from pentabot.errors import ConfigError, PentabotError
from pentabot.model.controller import ControlInput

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
        if version != observation.OBS_LAYOUT_VERSION:
            raise ConfigError(
                f"{where} uses observation layout version {version}, this build uses version "
                f"{observation.OBS_LAYOUT_VERSION}: re-export or retrain the policy"
            )
        n_scn = len(scenario.polarity)
        if n_coils != n_scn:
            raise ConfigError(f"{where} drives {n_coils} coils, scenario '{scenario.name}' has {n_scn}")
        if not np.isclose(period_s, scenario.control_period_s, rtol=1e-6):
            raise ConfigError(
                f"{where} was trained with a control period of {period_s} s, scenario '{scenario.name}' "
                f"runs at {scenario.control_period_s} s"
            )
        if meta["pentabot.remap"] not in ("0", "1"):
            raise ConfigError(f"{where}: metadata pentabot.remap must be '0' or '1', got {meta['pentabot.remap']!r}")
        self.remap = meta["pentabot.remap"] == "1"
        self._apply_remap = remap.apply_remap
        inputs = {i.name: i for i in self._session.get_inputs()}
        outputs = [o.name for o in self._session.get_outputs()]
        if INPUT_NAME not in inputs or OUTPUT_NAME not in outputs:
            raise ConfigError(
                f"{where} must have input 'obs' and output 'action', has inputs {list(inputs)} and outputs {outputs}"
            )
        self.obs_dim = observation.ObservationBuilder(scenario).obs_dim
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
        self.last_action = np.zeros(n_scn, np.float32)

    def reset(self) -> None:
        self.last_action = np.zeros(len(self.scenario.polarity), np.float32)

    def act(self, inp: ControlInput) -> np.ndarray:
        obs = np.asarray(inp.obs, np.float32).reshape(1, -1)
        if obs.shape[1] != self.obs_dim:
            raise PentabotError(f"{self.name}: observation has {obs.shape[1]} values, expected {self.obs_dim}")
        action = np.asarray(self._session.run([OUTPUT_NAME], {INPUT_NAME: obs})[0]).reshape(-1)
        if action.size != len(self.scenario.polarity):
            raise PentabotError(f"{self.name} returned {action.size} values, the rig has {len(self.scenario.polarity)} "
                                "coils: coils off")
        if not np.all(np.isfinite(action)):
            raise PentabotError(f"{self.name} returned a non-finite action {action.tolist()}: coils off")
        action = np.clip(action, -1.0, 1.0).astype(np.float32)
        self.last_action = action
        if not self.remap:
            return action.astype(float)
        # the policy's metadata decides, not the scenario's remap setting: it was trained that way
        duty = self._apply_remap(action[None, :].astype(float), np.asarray(inp.pos_m, float)[None, :], self.scenario,
                                 enabled=True)
        return np.clip(np.asarray(duty, float).reshape(-1), -1.0, 1.0)
