"""A probe's tool: a two-legged checkpoint trained without `observe_spot`, widened to the two inputs of it.

The new inputs (the pelvis' offset from its start spot, forward and left) get zero weights in the first
layer of the actor and of the critic, so the widened policy acts and values exactly as the original
did; fine-tuning (`ppo_jump.py --init-from OUT --env-kwargs '{"observe_spot": true}'`) then learns
what to do with them. The normaliser starts them at mean 0 and a standard deviation of `--spot-std`
metres (its running statistics, tens of millions of samples deep, would hardly move from whatever
they start at). Not part of the trainer: it exists for the round-14 probe of the exploration README.

    python results/exploration/2leg/widen_inputs.py IN.pt OUT.pt [--spot-std 0.3]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT))

import ppo_jump  # noqa: E402
from ranger_env import obs_layout  # noqa: E402


def widen(ckpt: dict, spot_std: float) -> dict:
    state = dict(ckpt["agent"])
    n = obs_layout(2)["a"].stop
    if ckpt["config"]["legs"] != 2 or state["obs_rms.mean"].shape != (n,):
        raise SystemExit(f"error: needs a two-legged checkpoint with {n} inputs (without observe_spot)")
    state["obs_rms.mean"] = torch.cat([state["obs_rms.mean"], torch.zeros(2, dtype=torch.float64)])
    state["obs_rms.var"] = torch.cat([state["obs_rms.var"], torch.full((2,), spot_std**2, dtype=torch.float64)])
    for net in ("actor_mean", "critic"):
        w = state[f"{net}.0.weight"]
        state[f"{net}.0.weight"] = torch.cat([w, torch.zeros(w.shape[0], 2, dtype=w.dtype)], dim=1)
    config = dict(ckpt["config"])
    config["env_config"] = {**config["env_config"], "observe_spot": True}
    config["widened"] = {"observe_spot": True, "spot_std": spot_std}
    # the optimizer's moments no longer fit the widened first layers; --init-from does not read them
    return {**ckpt, "agent": state, "config": config, "optimizer": None}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoint", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--spot-std", type=float, default=0.3, help="the normaliser's starting std of the offset [m]")
    args = parser.parse_args()
    ckpt = ppo_jump.load_checkpoint(args.checkpoint)
    ppo_jump.save_checkpoint(args.out, widen(ckpt, args.spot_std))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
