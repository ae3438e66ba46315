"""Standalone deterministic actors for deployment: ONNX, TorchScript or safetensors.

    files = export_policy(load_policy(Path("runs/masac-ca-1")), "onnx", Path("out/"))

Each role (leader, wingman) becomes one model: input `obs` [batch, D] float32 (the env's
observation vector as that UAV receives it, D = 12 with the default layout, normalised as
`policy.json` describes), output
`action` [batch, 2] float32 in [-1, 1] (tanh of the actor's mean: the deterministic
policy). Export verifies itself: the exported model, loaded by its own runtime, must match
the PyTorch actor within `TOLERANCE` on random observations. A policy trained behind the
geofence shield (`env.shield_horizon` > 0) still exports as the bare actors: the shield needs
the whole zone map, which no observation holds, so `policy.json` says (under "shield") that
these actors must fly behind it (`swarmctl.env.shield`).
"""

from __future__ import annotations

import hashlib
import json
import warnings
from pathlib import Path

import numpy as np
import torch
from torch import nn

from swarmctl import __version__
from swarmctl.config import to_toml
from swarmctl.env.observations import BODY_FRAME, GOAL_SCALE, OBS_BOUND, PLAN_PLUS, REL_SCALE, TTC_CAP, obs_fields
from swarmctl.errors import SwarmctlError

FORMATS = ("onnx", "torchscript", "safetensors")
SUFFIX = {"onnx": ".onnx", "torchscript": ".pt", "safetensors": ".safetensors"}
ROLES = ("leader", "wingman")
TOLERANCE = 1e-5
PLAN_TARGET_WORDS = {"leader": "leader", "goal": "goal",
                     "goal-wait": "goal, turned by the wait angle when early (swarmctl.env.observations.wait_angle)",
                     "goal-wait-track": "goal, turned by the wait angle when early, to the side of the leader's track it is on",
                     "goal-wait-hold": "goal, turned by the wait angle when early, to the side it is heading, held until its heading passes the other side's target",
                     "slot": "wingman's own formation slot Q_k while the leader flies, then the goal",
                     "slot-clear": "wingman's own formation slot Q_k while the leader flies and the slot is plan_margin clear of "
                                   "every zone rim, else the goal turned by the wait angle when early"}


class RoleActor(nn.Module):
    """One role's deterministic actor: obs (B, D) -> tanh(mean) (B, 2); D the observation's width
    (12 by default, 16 for masac-ca+, 20 for masac-ca+ on the planner layout)."""

    def __init__(self, weights: list[torch.Tensor], biases: list[torch.Tensor], act_dim: int = 2):
        super().__init__()
        layers: list[nn.Module] = []
        for i, (w, b) in enumerate(zip(weights, biases)):
            last = i == len(weights) - 1
            w, b = (w[:, :act_dim], b[..., :act_dim]) if last else (w, b)  # SAC: keep the mean half
            lin = nn.Linear(w.shape[0], w.shape[1])
            with torch.no_grad():
                lin.weight.copy_(w.T)
                lin.bias.copy_(b.reshape(-1))
            layers += [lin] if last else [lin, nn.ReLU()]
        self.net = nn.Sequential(*layers)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """obs (B, D) float32, normalised as policy.json says -> actions (B, 2) in [-1, 1]."""
        return torch.tanh(self.net(obs))


def role_actors(learner) -> dict[str, RoleActor]:
    """{"leader": ..., "wingman": ...} from a SacLearner or MaddpgLearner (members 0 and 1)."""
    stack = learner.actor
    out = {}
    for r, role in enumerate(ROLES):
        ws = [w.detach()[r].float() for w in stack.weights]
        bs = [b.detach()[r].float() for b in stack.biases]
        out[role] = RoleActor(ws, bs).eval()
    return out


def _reference(learner, role: str, obs: np.ndarray) -> np.ndarray:
    """The library's own deterministic actions for `obs` (B, D) as that role."""
    n, dim = obs.shape
    full = np.zeros((n, 2, dim), dtype=np.float32)
    full[:, 0 if role == "leader" else 1] = obs
    return learner.act(full, deterministic=True)[:, 0 if role == "leader" else 1]


def _save(model: RoleActor, fmt: str, path: Path, dim: int) -> None:
    example = torch.zeros(1, dim)
    if fmt == "onnx":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            torch.onnx.export(model, (example,), str(path), input_names=["obs"], output_names=["action"],
                              dynamic_axes={"obs": {0: "batch"}, "action": {0: "batch"}}, opset_version=17, dynamo=False)
    elif fmt == "torchscript":
        torch.jit.save(torch.jit.trace(model, example), str(path))
    else:
        from safetensors.torch import save_file

        save_file({k: v.contiguous() for k, v in model.state_dict().items()}, str(path))


def run_exported(fmt: str, path: Path, obs: np.ndarray) -> np.ndarray:
    """Actions (B, 2) of the exported model at `path`, run by its own runtime (onnxruntime,
    torch.jit, or numpy on the safetensors weights)."""
    obs = np.ascontiguousarray(obs, dtype=np.float32)
    if fmt == "onnx":
        import onnxruntime as ort

        sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        return sess.run(["action"], {"obs": obs})[0]
    if fmt == "torchscript":
        model = torch.jit.load(str(path))
        with torch.no_grad():
            return model(torch.from_numpy(obs)).numpy()
    from safetensors.numpy import load_file

    tensors = load_file(str(path))
    n_layers = len([k for k in tensors if k.endswith(".weight")])
    x = obs
    for i in range(n_layers):  # nn.Sequential indices: Linear at 0, 2, 4 ... (ReLU between)
        x = x @ tensors[f"net.{2 * i}.weight"].T + tensors[f"net.{2 * i}.bias"]
        x = np.maximum(x, 0.0) if i < n_layers - 1 else x
    return np.tanh(x)


def policy_manifest(policy, fmt: str, files: dict[str, str]) -> dict:
    """What `policy.json` holds: roles, observation layout and normalisation, action scaling, and
    whether the actors were trained behind the geofence shield (look-ahead s, margin m, the roles it flew)."""
    cfg = policy.cfg
    env = cfg.env
    text = to_toml(cfg)
    averaged = getattr(policy.learner, "actor_avg", None) is not None  # sac.policy_avg_tau > 0 (SAC variants)
    leader_fields, wingman_fields = obs_fields(env.observation)
    extras = {  # the layouts' columns beyond the first ten
        "plus": {"plus fields": f"relative vectors / {REL_SCALE:g} m (see swarmctl.env.observations); leader_speed, "
                 "leader_heading as speed, heading"},
        "relative-plus": {"plus fields": f"slot and nearest UAV in the body frame (forward, left) / {REL_SCALE:g} m; "
                          "leader_speed as speed; leader_heading_rel: leader heading minus own, wrapped, / pi"},
        "relative-tgo": {"leader_speed, tgo_gap": "wingmen: the leader's speed as speed; (t_go,leader - t_go,self) "
                         f"clipped to +-{cfg.reward.tgo_obs_cap:g} s, / {cfg.reward.tgo_obs_cap:g} (Eq. 16); zeros for the leader"},
    }
    extras["relative-tgo2"] = extras["relative-tgo"] | {"obstacle2_forward, obstacle2_left": "second-nearest zone centre, "
                                                       f"body frame / {REL_SCALE:g} m (the nearest when only one zone is in play)"}
    extras["relative-tgo-plan"] = extras["relative-tgo"] | {"plan_cos, plan_sin": "cos, sin of the local planner's heading "
                                                           "minus own (swarmctl.env.planner: around the zones toward the goal, "
                                                           f"for wingmen toward the {PLAN_TARGET_WORDS[env.plan_target]}; "
                                                           f"{env.plan_margin:g} m clear of every zone rim"
                                                           + (f"; turn cost {env.plan_turn_cost:g} rad per rad of turn"
                                                              if env.plan_turn_cost else "") + ")"
                                                           + ("; plan_sin is +-1 (the turn's side) where plan_cos < 0"
                                                              if env.plan_saturate else "")}
    extras["relative-tgo-plan-ttc"] = extras["relative-tgo-plan"] | {"plan_ttc": "1 - t / "
                                                                     f"{TTC_CAP:g} s clipped to [0, 1], t the time until the UAV, "
                                                                     f"flying straight on, comes within {env.plan_margin:g} m of a zone rim"}
    extras[PLAN_PLUS] = extras["relative-tgo-plan-ttc"] | {
        "slot_forward, slot_left, nearest_forward, nearest_left, leader_heading_rel": "wingmen: own slot and nearest UAV in "
        f"the body frame (forward, left) / {REL_SCALE:g} m; leader heading minus own, wrapped, / pi; zeros for the leader"}
    extra = extras.get(env.observation, {})

    def speed(limits) -> dict:
        return {"v_min_m_s": limits.speed_min, "v_max_m_s": limits.speed_max}

    shielded = env.shield_horizon > 0
    shield = {"trained_with_shield": shielded, "horizon_s": env.shield_horizon, "margin_m": env.shield_margin,
              "roles": env.shield_roles,
              "note": ("trained behind the geofence shield (swarmctl.env.shield, docs/model.md deviation 37): fly these "
                       "actors behind it; on their own they fly into zones") if shielded else
                      "trained without the geofence shield; it can be added in flight (swarmctl eval --shield 2)"}

    return {
        "format": "swarmctl-policy-1", "swarmctl_version": __version__, "algo": policy.algo,
        "checkpoint": policy.source, "episodes_trained": policy.episodes_trained,
        "config_sha256": hashlib.sha256(text.encode()).hexdigest(), "model_format": fmt, "files": files,
        "input": {"name": "obs", "shape": ["batch", len(leader_fields)], "dtype": "float32"},
        "output": {"name": "action", "shape": ["batch", 2], "dtype": "float32", "range": [-1.0, 1.0],
                   "deterministic": "tanh of the actor's mean",
                   "actor": f"Polyak average, tau {cfg.sac.policy_avg_tau:g}" if averaged else "live"},
        "observation": {
            "layout": env.observation, "leader": list(leader_fields), "wingman": list(wingman_fields),
            "normalisation": {
                "x": f"2 x / {env.width} - 1 (m)", "y": f"2 y / {env.height} - 1 (m)",
                "heading": "psi / pi (psi in (-pi, pi], rad)", "speed": "2 (v - v_min) / (v_max - v_min) - 1 (the role's range)",
                **({"goal_forward, goal_left": f"goal offset in the UAV's body frame (forward, left) / {GOAL_SCALE:g} m",
                    "obstacle_forward, obstacle_left": f"nearest zone centre, same frame / {REL_SCALE:g} m",
                    "leader_x, leader_y": "as x, y"} if env.observation in BODY_FRAME
                   else {"goal_x, goal_y, obstacle_x, obstacle_y, leader_x, leader_y": "as x, y"}),
                "of, win": "0 or 1 (leader only: inside 2 R_O of the nearest zone; arrived)",
                "clip": [-OBS_BOUND, OBS_BOUND],
                **extra,
            },
            "speed_ranges": {"leader": speed(env.leader), "wingman": speed(env.wingman)},
        },
        "action": {
            "layout": ["acceleration", "turn_rate"],
            "scaling": {
                role: {"acceleration_m_s2": lim.accel_max, "turn_rate_rad_s": lim.turn_rate_max}
                for role, lim in (("leader", env.leader), ("wingman", env.wingman))
            },
            "physical": "u = action[0] * acceleration_m_s2, omega = action[1] * turn_rate_rad_s",
        },
        "dt_s": {"train": env.dt, "paper_test": env.eval_dt},
        "shield": shield,
    }


def export_policy(policy, fmt: str, out: Path, *, samples: int = 1024, seed: int = 0) -> dict[str, Path]:
    """Write the role models and policy.json to `out`; verify each against the PyTorch actor.

    Returns {"leader": path, "wingman": path, "manifest": path}. SwarmctlError for an unknown
    format, a random policy, an unwritable folder or a failed verification."""
    if fmt not in FORMATS:
        raise SwarmctlError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    if policy.learner is None:
        raise SwarmctlError("the random policy has no networks to export")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".swarmctl-write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as err:
        raise SwarmctlError(f"--out {out}: cannot write there ({err.strerror or err})") from None
    dim = policy.learner.obs_dim
    obs = np.random.default_rng(seed).uniform(-1.0, 1.0, (samples, dim)).astype(np.float32)
    files: dict[str, Path] = {}
    for role, model in role_actors(policy.learner).items():
        path = out / f"{role}{SUFFIX[fmt]}"
        _save(model, fmt, path, dim)
        err = float(np.abs(run_exported(fmt, path, obs) - _reference(policy.learner, role, obs)).max())
        if not err <= TOLERANCE:
            raise SwarmctlError(f"exported {role} model differs from the PyTorch actor by {err:.2e} (> {TOLERANCE:g})")
        files[role] = path
    manifest = out / "policy.json"
    manifest.write_text(json.dumps(policy_manifest(policy, fmt, {r: p.name for r, p in files.items()}), indent=2) + "\n")
    files["manifest"] = manifest
    return files
