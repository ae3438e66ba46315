"""Reading and writing configurations: TOML files, `section.key=value` overrides, validation.

    cfg = load_config("configs/paper.toml", overrides=["env.dt=0.1"])
    text = to_toml(cfg)           # what a run saves; load_config reads it back to an equal Config

Unknown keys, wrong types and out-of-range values raise ConfigError naming the dotted key.
"""

from __future__ import annotations

import tomllib
from dataclasses import fields, is_dataclass, replace
from pathlib import Path
from typing import Any, Iterable

from swarmctl.config import Config
from swarmctl.errors import ConfigError

def _coerce(value: Any, default: Any, key: str) -> Any:
    """`value` converted to the type of `default`, or ConfigError naming `key`."""
    if isinstance(default, bool):
        if isinstance(value, bool):
            return value
    elif isinstance(default, int):
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif isinstance(default, float):
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif isinstance(default, str):
        if isinstance(value, str):
            return value
    elif isinstance(default, tuple):
        if isinstance(value, (list, tuple)) and all(isinstance(v, int) and not isinstance(v, bool) for v in value):
            return tuple(value)
    raise ConfigError(key, f"expected {type(default).__name__}, got {value!r}")


def _merge(base: Any, data: Any, prefix: str) -> Any:
    """A copy of dataclass `base` with the entries of the nested dict `data` applied."""
    if not isinstance(data, dict):
        raise ConfigError(prefix.rstrip("."), f"expected a table, got {data!r}")
    names = {f.name for f in fields(base)}
    changes = {}
    for key, value in data.items():
        if key not in names:
            raise ConfigError(f"{prefix}{key}", "unknown config key")
        current = getattr(base, key)
        if is_dataclass(current):
            changes[key] = _merge(current, value, f"{prefix}{key}.")
        else:
            changes[key] = _coerce(value, current, f"{prefix}{key}")
    try:
        return replace(base, **changes)
    except ConfigError as err:
        raise err.under(prefix) from None


def _parse_override(text: str) -> dict[str, Any]:
    """``"env.leader.speed_max=300"`` as the nested dict ``{"env": {"leader": {"speed_max": 300}}}``."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key or any(not part for part in key.split(".")):
        raise ConfigError(key, f"override {text!r} must look like section.key=value")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()  # a bare word such as masac-ca is taken as a string
    nested: dict[str, Any] = {}
    node = nested
    parts = key.split(".")
    for part in parts[:-1]:
        node = node.setdefault(part, {})
    node[parts[-1]] = value
    return nested


def load_config(path: str | Path | None = None, overrides: Iterable[str] = ()) -> Config:
    """The configuration from TOML file `path` (defaults if None) with `section.key=value` overrides.

    Raises ConfigError for a missing or unparsable file, an unknown key, a wrong type or
    an out-of-range value; the message names the key. The file's values and the overrides
    are merged (later ones win) and validated together, in any order.
    """
    data: dict[str, Any] = {}
    if path is not None:
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text())
        except FileNotFoundError:
            raise ConfigError("", f"config file not found: {path}") from None
        except (OSError, UnicodeDecodeError) as err:
            raise ConfigError("", f"cannot read config file {path}: {err}") from None
        except tomllib.TOMLDecodeError as err:
            raise ConfigError("", f"config file {path} is not valid TOML: {err}") from None
    apply_overrides(data, overrides)  # merged into the file's values first and validated together, so their order does not matter
    return _merge(Config(), data, "")


def apply_overrides(data: dict[str, Any], overrides: Iterable[str]) -> dict[str, Any]:
    """Merge `section.key=value` overrides into the nested config dict `data` (in place, later
    ones win; not validated: `config_from_dict` does that) and return it. ConfigError for an
    override that is not `section.key=value`."""
    for text in overrides:
        _deep_update(data, _parse_override(text))
    return data


def _deep_update(dst: dict[str, Any], src: dict[str, Any]) -> None:
    """Merge nested dict `src` into `dst` in place (src's values win)."""
    for key, value in src.items():
        if isinstance(value, dict) and isinstance(dst.get(key), dict):
            _deep_update(dst[key], value)
        else:
            dst[key] = value


# Keys added after runs were first saved, with the value that every run saved without them used
# (or a function of the saved section giving it).
LEGACY_DEFAULTS: dict[tuple[str, str], Any] = {
    ("sac", "n_step"): 1,  # 3-step targets became the default in session 5
    ("env", "observation"): "paper",  # the relative observation became the default in session 7
    ("sac", "policy_avg_tau"): 0.0,  # the averaged evaluation actor became the default in session 7
    ("sac", "critic_norm"): False,  # layer-normalised critics became the default in session 8
    ("sac", "backward"): "autograd",  # the fused (hand-written) backward became the default in session 11
    ("reward", "tgo_obs_cap"): lambda reward: reward.get("tgo_cap", 10.0),  # one knob clipped both before session 22
    ("env", "plan_target"): "leader",  # saved since session 31; the planner's heading became the default in session 42
    ("env", "plan_turn_cost"): 0.0,  # saved since session 34
}


def config_from_dict(data: dict[str, Any]) -> Config:
    """A Config from the nested dict form (as saved in a run), validated like a file. A saved
    config that predates a key of LEGACY_DEFAULTS gets the value its run used, not today's
    default, so an old run resumes, evaluates and reports as it was trained."""
    data = {k: dict(v) if isinstance(v, dict) else v for k, v in data.items()}
    for (section, key), value in LEGACY_DEFAULTS.items():
        if isinstance(data.get(section), dict) and key not in data[section]:
            data[section][key] = value(data[section]) if callable(value) else value
    return _merge(Config(), data, "")


def to_dict(cfg: Any) -> dict[str, Any]:
    """Nested plain-dict form of a config dataclass (tuples become lists)."""
    out: dict[str, Any] = {}
    for f in fields(cfg):
        value = getattr(cfg, f.name)
        if is_dataclass(value):
            out[f.name] = to_dict(value)
        elif isinstance(value, tuple):
            out[f.name] = list(value)
        else:
            out[f.name] = value
    return out


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")


def to_toml(cfg: Config) -> str:
    """The resolved config as TOML text that `load_config` reads back to an equal Config."""
    lines: list[str] = []

    def emit(table: dict[str, Any], name: str) -> None:
        scalars = {k: v for k, v in table.items() if not isinstance(v, dict)}
        if name:
            lines.append(f"[{name}]")
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in scalars.items())
        lines.append("")
        for k, v in table.items():
            if isinstance(v, dict):
                emit(v, f"{name}.{k}" if name else k)

    emit(to_dict(cfg), "")
    return "\n".join(lines).strip() + "\n"
