"""The paper's own figures (Millerdurai et al., 3DV 2024), for reference beside ours.

Values transcribed from the paper's Tables 1, 3 and 4 (R-AUC and RR-AUC over 0–100 mm, Coll% in percent).
"""

from __future__ import annotations

from collections.abc import Mapping

__all__ = ["ACTION_LABELS", "PAPER_TABLE1", "PAPER_TABLE3", "PAPER_TABLE4", "paper_row"]

#: Table 3 (Ev2Hands-S): switches (representation, attention, seg, ial) → (row, R-AUC, RR-AUC, Coll%).
PAPER_TABLE3: dict[tuple[str, str, str, str], tuple[str, float, float, float]] = {
    ("lnes", "none", "none", "disabled"): ("LNES", 0.56, 0.46, 8.13),
    ("raw", "none", "none", "disabled"): ("Raw events", 0.62, 0.46, 7.98),
    ("ec", "none", "none", "disabled"): ("Event Cloud (EC)", 0.66, 0.53, 8.39),
    ("ec", "feature_wise", "none", "disabled"): ("EC+Attention", 0.69, 0.57, 8.38),
    ("ec", "feature_wise", "supervised", "disabled"): ("EC+Attention+L_seg", 0.75, 0.66, 8.39),
    ("ec", "feature_wise", "supervised", "enabled"): ("EC+Attention+L_seg+IAL", 0.72, 0.63, 6.69),
}

#: Table 4 (Ev2Hands-R): switches (representation, attention, seg, ial, finetune) → (row, R-AUC, RR-AUC,
#: Coll%).
PAPER_TABLE4: dict[tuple[str, str, str, str, str], tuple[str, float, float, float]] = {
    ("ec", "none", "none", "disabled", "none"): ("Event Cloud (EC)", 0.35, 0.37, 7.53),
    ("ec", "feature_wise", "none", "disabled", "none"): ("EC+Attention", 0.38, 0.40, 7.62),
    ("ec", "feature_wise", "supervised", "disabled", "none"): ("EC+Attention+L_seg", 0.41, 0.43, 7.52),
    ("ec", "feature_wise", "supervised", "enabled", "none"): ("EC+Attention+L_seg+IAL", 0.39, 0.41, 7.49),
    ("ec", "feature_wise", "supervised", "enabled", "real"): ("EC+Attention+L_seg+IAL+FT", 0.64, 0.52, 5.12),
}

#: Table 1 (Ev2Hands-R, Ev2Hands row): action → (R-AUC, RR-AUC).
PAPER_TABLE1: dict[str, tuple[float, float]] = {
    "palm_wave": (0.66, 0.53),
    "dorsal_wave": (0.69, 0.54),
    "wrist_rotation": (0.63, 0.52),
    "articulation": (0.63, 0.52),
    "clap": (0.65, 0.54),
    "intersection": (0.60, 0.50),
    "occlusion": (0.63, 0.54),
    "free_style": (0.62, 0.50),
    "avg": (0.64, 0.52),
}

ACTION_LABELS = {
    "palm_wave": "Palm wave",
    "dorsal_wave": "Dorsal wave",
    "wrist_rotation": "Wrist rot.",
    "articulation": "Articulation",
    "clap": "Clap",
    "intersection": "Intersection",
    "occlusion": "Occlusion",
    "free_style": "Free Style",
    "avg": "Avg.",
}


def paper_row(switches: Mapping[str, str], dataset: str) -> tuple[str, str, float, float, float] | None:
    """``(table, row label, R-AUC, RR-AUC, Coll%)`` of the paper matching a run's switches, or None.

    ``dataset`` ``"synthetic"`` looks in Table 3 (Ev2Hands-S), ``"real"`` in Table 4 (Ev2Hands-R).
    """
    s = {k: str(v) for k, v in switches.items()}
    rep, att = s.get("representation", "ec"), s.get("attention", "none")
    seg, ial, ft = s.get("seg", "none"), s.get("ial", "disabled"), s.get("finetune", "none")
    if dataset == "real":
        hit4 = PAPER_TABLE4.get((rep, att, seg, ial, ft))
        return None if hit4 is None else ("Table 4", *hit4)
    if ft != "none":
        return None
    hit3 = PAPER_TABLE3.get((rep, att, seg, ial))
    return None if hit3 is None else ("Table 3", *hit3)
