"""Presets: named bundles of settings, the base layer under a config file and flags.

``paper``
    The paper's method exactly: joint angles, enhanced LBG with S = 4 (in degrees) and
    T = 0.2, symmetric Hausdorff, threshold 15. It is also what an empty config gives, so
    its row in every table is the reference.
``mocap``
    For motion capture, chosen on synthetic clips and one half of the shared clips' styles
    and confirmed on the other half (docs/quality.md has the numbers and the rules):
    joint positions (independent of the rig's Euler orders and rest pose) with their
    velocities over half a second (the direction of travel, which a set of poses forgets),
    keyframes every 1/12 s from dense files (a codebook keeps its 16 codewords however dense
    the keyframes, so they cost little), 16 codewords by LBG (codebook size saturates at 16),
    modified Hausdorff (less ruled by one outlying codeword), and a threshold calibrated to
    the database: the distance under which the closest 5% of pairs of stored motions fall.

``capture`` (the default for motion capture)
    Joint positions plus the trajectory block (pelvis velocity in its heading frame, turning
    rate and height, unit-free by body size and a 1 s horizon: engine/features/trajectory.py),
    16 codewords by LBG, an exact first stage by the distance of the codebooks' weighted
    centroids (EMD's lower bound, one search of the centroid index), and a re-rank of its
    first 10 candidates (the hits a query returns by default) by DTW within a 0.5 s window
    (+) mean pose, each over its median (engine/database/cascade.py).

``mixed-rigs``
    ``capture`` on the canonical body (the ``canonical`` kind: 19 body points found in any
    humanoid rig, in percent of leg length), for a library that mixes rigs, units and naming
    conventions; on the one-rig shared set it costs about 0.04 cross-style mAP against
    ``capture`` (docs/quality.md).

A preset is a partial config document; keys given in the config file or by flags override
its values, key by key.
"""

from __future__ import annotations

from typing import Any, Mapping

from engine.errors import ConfigError

PRESETS: dict[str, dict[str, dict]] = {
    "paper": {
        "features": {"kind": "angles", "params": {"velocity_horizon_s": 0.0}},
        "quantizer": {"method": "enhanced-lbg", "target_distortion": 4.0, "improvement_threshold": 0.2,
                      "target_unit": "absolute", "insertion": "random", "distortion": "mean"},
        "search": {"distance": "hausdorff", "radius": 15.0},
    },
    "mocap": {
        "features": {"kind": "positions", "params": {"velocity_horizon_s": 0.5}, "keyframes": {"step_s": 1 / 12}},
        "quantizer": {"method": "lbg", "size": 16, "improvement_threshold": 0.2},
        "search": {"distance": "modified_hausdorff", "radius": "auto", "radius_quantile": 0.05},
    },
    # positions + the trajectory block, a centroid first stage, DTW (+) mean pose re-rank (docs/quality.md)
    "capture": {
        "features": {"kind": "positions",
                     "params": {"velocity_horizon_s": 0.0, "trajectory_weight": 1.0, "trajectory_horizon_s": 1.0,
                                # by the protocol (docs/quality.md): turning helps on the travel set and on
                                # every half of both shared splits; height does not (half B)
                                "trajectory_turn_weight": 1.0, "trajectory_height_weight": 0.0},
                     "keyframes": {"step_s": 1 / 6}},
        "quantizer": {"method": "lbg", "size": 16, "improvement_threshold": 0.2},
        # speed (docs/quality.md): the centroid first stage instead of EMD, K = k = 10,
        # a 0.5 s window (half a gait cycle of timing difference between two performances)
        "search": {"distance": "centroid", "radius": "auto", "radius_quantile": 0.05},
        "cascade": {"candidates": 10, "alignment": "dtw", "window_s": 0.5, "fusion": ["dtw", "mean_pose"]},
    },
}

# ``mixed-rigs``: ``capture`` on the canonical body (engine/body/canonical.py), for a library
# that mixes rigs, units and naming conventions: the one change is the feature kind.
PRESETS["mixed-rigs"] = {**PRESETS["capture"],
                         "features": {**PRESETS["capture"]["features"], "kind": "canonical"}}

#: The sub-tables merged key by key rather than replaced.
_NESTED = {("features", "params"), ("features", "keyframes"), ("index", "options")}


def preset_document(name: str) -> dict[str, dict]:
    """The partial config document of preset ``name``."""
    try:
        preset = PRESETS[name]
    except KeyError:
        raise ConfigError(f"unknown preset {name!r}; valid: {', '.join(PRESETS)}") from None
    return {section: {k: (dict(v) if isinstance(v, dict) else v) for k, v in values.items()}
            for section, values in preset.items()}


def layered(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``over`` on top of ``base``: sections merged key by key (and the nested tables of
    :data:`_NESTED` too); anything that is not a table in ``over`` replaces ``base``'s."""
    merged: dict[str, Any] = {k: v for k, v in base.items()}
    for section, values in over.items():
        below = merged.get(section)
        if not isinstance(values, Mapping) or not isinstance(below, Mapping):
            merged[section] = values
            continue
        table = dict(below)
        for key, value in values.items():
            if (section, key) in _NESTED and isinstance(value, Mapping) and isinstance(table.get(key), Mapping):
                table[key] = {**table[key], **value}
            else:
                table[key] = value
        merged[section] = table
    return merged
