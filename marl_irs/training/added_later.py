"""Config keys added after checkpoints were written (:data:`ADDED_LATER`) and how the
fingerprint leaves them out at their old-behaviour defaults, so that older checkpoints resume.

A new key of ``configs/sac.yaml`` whose default reproduces the behaviour before it goes here
with that default (``tests/test_checkpoints.py`` pins the fingerprints of older runs)."""

from __future__ import annotations

from typing import Any

__all__ = ["ADDED_LATER", "without_added_later"]

#: config keys added after checkpoints were written, with the default that reproduces the
#: behaviour before them: a checkpoint without the key is read as having that default
ADDED_LATER: dict[str, Any] = {
    "env.assignment_work_limit": None,
    "env.phase_update_s": None,
    "env.channel.cell_gain": "pattern",
    "env.channel.multiuser": "multicast",
    "env.inter_uav": "incoherent",
    "env.episode_mode": "trajectory",
    "env.hillclimb_steps": 20,
    "eval.work_limit": None,
    "eval.reference": False,
    "env.observation": "absolute",
    "network.arch": "mlp",
    "device": "cpu",
    "env.reward_scale_of": "paper",
    "env.train.random_schedule": "uniform",
    "env.action_base": "none",
    "env.residual_power": 1.0,
    "env.base_scores": False,
    "env.base_levels": 3,
    "optim.action_l2": 0.0,
    "optim.action_l2_levels": None,
    "eval.greedy_assignment": None,
    "eval.reference_starts": "all",
}


def without_added_later(section: str, tree: dict) -> dict:
    """``tree`` (the ``section`` node of a config dict, e.g. ``"env"``) with every
    :data:`ADDED_LATER` key of that section removed where it holds its default (in place;
    returned)."""
    for key, default in ADDED_LATER.items():
        path = key.split(".")
        if path[0] != section:
            continue
        node: Any = tree
        for part in path[1:-1]:
            node = node.get(part, {}) if isinstance(node, dict) else {}
        if isinstance(node, dict) and path[-1] in node and node[path[-1]] == default:
            node.pop(path[-1])
    return tree
