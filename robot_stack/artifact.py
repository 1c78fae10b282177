"""The policy artifact: `policy.onnx` + `manifest.json`, the only contract between training and robot.

Pure Python + numpy (no torch, no onnxruntime): the runtime loads and validates a manifest
before it creates an inference session. Schema (format_version 1), all keys required:

- `format_version` (int, 1), `onnx_file` (str, relative to the manifest), `onnx_sha256` (hex);
- `input_name`, `output_name` (str): the ONNX graph's tensor names; input float32 (B, size),
  output float32 (B, n_actions) Q-values, the policy acts by argmax;
- `observation`: `{"features": [...], "window": int, "size": int, ...}` (observation.py);
- `action_set`: `{"name": "grid4", "names": [...], "primitives": [...]}` (actions.py); the
  names and primitives must equal the runtime's table for that name;
- `env`: map spec, map seed, mode, movers, reward scheme and weights, step limit;
- `algorithm`: `{"name": preset, "seed": int, "hyperparameters": {...}}`;
- `evaluation`: figures measured by `robot-stack eval` (may be `{}` before evaluation);
- `golden`: `{"observations": [[...]], "q_values": [[...]]}`, a few inputs and the outputs torch
  produced, so the runtime can check its onnxruntime gives the same numbers before arming.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from robot_stack.errors import UserInputError
from robot_stack.navigation.actions import ActionSet, get_action_set
from robot_stack.navigation.observation import ObservationSpec

FORMAT_VERSION = 1
GOLDEN_TOLERANCE = 1e-4  # max |Δ Q| between the manifest's golden outputs and a runtime's


@dataclass(frozen=True)
class Manifest:
    """A validated manifest.json. Build one with `load_manifest` or directly, then `write_manifest`."""

    onnx_sha256: str
    observation: dict[str, Any]
    action_set: dict[str, Any]
    env: dict[str, Any]
    algorithm: dict[str, Any]
    golden: dict[str, list[list[float]]]
    evaluation: dict[str, Any] = field(default_factory=dict)
    onnx_file: str = "policy.onnx"
    input_name: str = "obs"
    output_name: str = "q_values"
    format_version: int = FORMAT_VERSION

    @property
    def observation_spec(self) -> ObservationSpec:
        return ObservationSpec.from_json(self.observation)

    @property
    def actions(self) -> ActionSet:
        return get_action_set(str(self.action_set["name"]))

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


_TYPES: dict[str, type | tuple[type, ...]] = {
    "format_version": int, "onnx_file": str, "onnx_sha256": str, "input_name": str,
    "output_name": str, "observation": dict, "action_set": dict, "env": dict, "algorithm": dict,
    "evaluation": dict, "golden": dict,
}


def _require(path: Path, data: dict[str, Any], key: str, kind: type | tuple[type, ...]) -> Any:
    if key not in data:
        raise UserInputError(f"{path}: missing field {key!r}")
    value = data[key]
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        raise UserInputError(f"{path}: field {key!r} has the wrong type ({type(value).__name__})")
    return value


def load_manifest(path: str | Path) -> Manifest:
    """Read and validate a manifest; raises UserInputError naming the file and the field.

    Checks types, the format version, that the observation spec is valid and its size matches,
    that the action set is known and equal to this runtime's table, and that the golden vector
    has the right shapes. Does not check the ONNX hash (see `verify_onnx`).
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise UserInputError(f"{path}: no such manifest") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UserInputError(f"{path}: cannot read: {exc}") from None
    except json.JSONDecodeError as exc:
        raise UserInputError(f"{path}: line {exc.lineno}: not valid JSON ({exc.msg})") from None
    if not isinstance(data, dict):
        raise UserInputError(f"{path}: expected a JSON object at the top level")
    values = {key: _require(path, data, key, kind) for key, kind in _TYPES.items()}
    if values["format_version"] != FORMAT_VERSION:
        raise UserInputError(f"{path}: field 'format_version' is {values['format_version']}, "
                             f"this runtime reads {FORMAT_VERSION}")
    sha = values["onnx_sha256"]
    if len(sha) != 64 or any(c not in "0123456789abcdef" for c in sha):
        raise UserInputError(f"{path}: field 'onnx_sha256' is not a 64-digit lowercase hex sha256")
    obs = values["observation"]
    try:
        spec = ObservationSpec.from_json(obs)
    except (KeyError, TypeError, ValueError) as exc:
        raise UserInputError(f"{path}: field 'observation': {exc}") from None
    if obs.get("size") != spec.size:
        raise UserInputError(f"{path}: field 'observation.size' is {obs.get('size')}, "
                             f"the features and window give {spec.size}")
    aset = values["action_set"]
    try:
        known = get_action_set(str(aset.get("name")))
    except UserInputError as exc:
        raise UserInputError(f"{path}: field 'action_set.name': {exc}") from None
    if aset != known.to_json():
        raise UserInputError(f"{path}: field 'action_set' differs from this runtime's "
                             f"{known.name!r} table (names or motion primitives)")
    _check_golden(path, values["golden"], spec.size, known.n)
    return Manifest(**values)


def _check_golden(path: Path, golden: dict[str, Any], size: int, n_actions: int) -> None:
    obs, q = golden.get("observations"), golden.get("q_values")
    if not isinstance(obs, list) or not isinstance(q, list) or not obs or len(obs) != len(q):
        raise UserInputError(f"{path}: field 'golden' needs equal-length, non-empty "
                             "'observations' and 'q_values' lists")
    for i, (o, v) in enumerate(zip(obs, q, strict=True)):
        if not (isinstance(o, list) and len(o) == size and isinstance(v, list) and len(v) == n_actions):
            raise UserInputError(f"{path}: field 'golden' row {i}: expected {size} inputs and "
                                 f"{n_actions} Q-values")
        if not all(isinstance(x, int | float) for x in o + v):
            raise UserInputError(f"{path}: field 'golden' row {i}: values must be numbers")


def write_manifest(manifest: Manifest, path: str | Path) -> None:
    """Write manifest.json (sorted keys, indented) atomically."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(manifest.to_json(), indent=2, sort_keys=True) + "\n")
    tmp.replace(path)


def sha256_file(path: str | Path) -> str:
    """Lowercase hex sha256 of a file's bytes (reads in 1 MiB chunks)."""
    h = hashlib.sha256()
    with Path(path).open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def onnx_path(manifest: Manifest, manifest_path: str | Path) -> Path:
    """The ONNX file a manifest names, relative to the manifest's directory."""
    return Path(manifest_path).parent / manifest.onnx_file


def verify_onnx(manifest: Manifest, manifest_path: str | Path) -> Path:
    """Check the ONNX file exists and matches `onnx_sha256`; returns its path.

    Raises UserInputError (naming the file) on a missing file or a hash mismatch.
    """
    onnx = onnx_path(manifest, manifest_path)
    if not onnx.is_file():
        raise UserInputError(f"{manifest_path}: field 'onnx_file': {onnx} does not exist")
    actual = sha256_file(onnx)
    if actual != manifest.onnx_sha256:
        raise UserInputError(f"{onnx}: sha256 {actual[:12]}… does not match the manifest's "
                             f"{manifest.onnx_sha256[:12]}…")
    return onnx
