"""Per-hand presence thresholds calibrated on validation windows (docs/tracking.md, "Presence calibration").

The network gives a presence logit per hand and window; the tracker turns ``sigmoid(logit)`` into
present / absent with a two-threshold hysteresis (``presence_on`` / ``presence_off``). A fixed 0.5 assumes
the network's probabilities are calibrated; trained on clips where hands are nearly always there, they are
not (issue 17: both hands "present" on hand-free recordings). :func:`calibrate_presence` picks each hand's
threshold on labelled validation windows:

* ``rule="balanced_accuracy"`` (default): the threshold that maximises the balanced accuracy
  ``(TPR + TNR) / 2`` of present vs absent windows. Validation mixes hold few absent windows per hand
  (single-hand and hand-free clips are 10-25 % of them), so plain accuracy would be maximised by calling the
  hand present almost always, which is the failure to fix; balanced accuracy weighs a missed hand and a
  phantom hand equally whatever the mix.
  A hand whose best balanced accuracy stays below ``min_balanced_accuracy`` (0.6) keeps the default:
  its presence head does not tell the windows apart, and a threshold fitted to noise would switch it off.
* ``rule="fpr"``: the lowest threshold whose false-positive rate on the absent windows is at most
  ``max_false_positive_rate`` (the most hands found with at most that share of phantom hands), for when
  phantom hands on hand-free scenes cost more than missed ones.

Candidate thresholds lie midway (in logit space) between consecutive distinct logits, below the lowest and
above the highest, so a chosen threshold separates the windows it was chosen on with a margin. The
hysteresis band is ``sigmoid(logit(θ) ± hysteresis_logit)``; the default ``log(1.5)`` maps θ = 0.5 to the
tracker's uncalibrated 0.4 / 0.6.

:class:`PresenceCalibration` is stored in a checkpoint's ``hyper_parameters.presence_calibration`` (by
``python -m ev2hands.calibrate_presence ... write_checkpoint=PATH`` or ``python -m ev2hands.export_pretrained
CKPT --presence FILE``), where :meth:`ev2hands.predict.Tracker.from_checkpoint` reads it.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "DEFAULT_HYSTERESIS_LOGIT",
    "DEFAULT_MIN_BALANCED_ACCURACY",
    "HPARAM_KEY",
    "RULES",
    "PresenceCalibration",
    "calibrate_presence",
    "calibration_from_hparams",
    "hysteresis_pair",
]

RULES = ("balanced_accuracy", "fpr")
HPARAM_KEY = "presence_calibration"
"""The checkpoint ``hyper_parameters`` key holding :meth:`PresenceCalibration.to_dict`."""
DEFAULT_MIN_BALANCED_ACCURACY = 0.6
"""Below this best balanced accuracy a hand keeps the default threshold (``balanced_accuracy`` rule)."""
DEFAULT_HYSTERESIS_LOGIT = math.log(1.5)
"""Half-width of the hysteresis band in logit units: θ = 0.5 gives off / on = 0.4 / 0.6."""
HANDS = ("left", "right")


def _sigmoid(x: float) -> float:
    return 1.0 / (1.0 + math.exp(-x)) if x >= 0 else math.exp(x) / (1.0 + math.exp(x))


@dataclass(frozen=True)
class PresenceCalibration:
    """Per-hand presence thresholds ``[left, right]`` (probabilities) and how they were chosen.

    ``on`` / ``off``: the tracker's hysteresis thresholds; ``hands``: per hand the window counts, the
    rates at the threshold on the calibration windows (``tpr``, ``fpr``, ``balanced_accuracy``) and
    ``status`` (``"calibrated"``, or why the default was kept).
    """

    thresholds: tuple[float, float]
    on: tuple[float, float]
    off: tuple[float, float]
    rule: str
    max_false_positive_rate: float | None = None
    hands: tuple[dict[str, Any], ...] = field(default_factory=tuple)
    source: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON / checkpoint-safe primitives."""
        return {
            "thresholds": [float(v) for v in self.thresholds],
            "on": [float(v) for v in self.on],
            "off": [float(v) for v in self.off],
            "rule": self.rule,
            "max_false_positive_rate": self.max_false_positive_rate,
            "hands": [dict(h) for h in self.hands],
            "source": dict(self.source),
        }

    @classmethod
    def from_dict(cls, value: Any, where: str = "presence_calibration") -> PresenceCalibration:
        """Parse :meth:`to_dict`'s output (e.g. from an untrusted checkpoint or JSON file).

        Raises:
            ValueError: naming ``where`` and the field that is missing or wrong.
        """
        if not isinstance(value, Mapping):
            raise ValueError(f"{where}: expected a mapping, got {type(value).__name__}")

        def pair(key: str) -> tuple[float, float]:
            v = value.get(key)
            ok = isinstance(v, (list, tuple)) and len(v) == 2
            ok = ok and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
            if not ok or not all(0.0 <= float(x) <= 1.0 for x in v):
                raise ValueError(
                    f"{where}.{key}: expected two probabilities in [0, 1] (left, right), got {v!r}"
                )
            return float(v[0]), float(v[1])

        thresholds, on, off = pair("thresholds"), pair("on"), pair("off")
        for h in range(2):
            if not off[h] <= on[h]:
                raise ValueError(f"{where}: {HANDS[h]} hand's off threshold {off[h]} is above its on {on[h]}")
        rule = value.get("rule")
        if rule not in RULES:
            raise ValueError(f"{where}.rule: expected one of {list(RULES)}, got {rule!r}")
        fpr = value.get("max_false_positive_rate")
        if fpr is not None and not isinstance(fpr, (int, float)):
            raise ValueError(f"{where}.max_false_positive_rate: expected a number or null, got {fpr!r}")
        hands = value.get("hands") or []
        source = value.get("source") or {}
        if not isinstance(hands, (list, tuple)) or not all(isinstance(h, Mapping) for h in hands):
            raise ValueError(f"{where}.hands: expected a list of mappings")
        if not isinstance(source, Mapping):
            raise ValueError(f"{where}.source: expected a mapping")
        return cls(
            thresholds, on, off, str(rule), None if fpr is None else float(fpr),
            tuple(dict(h) for h in hands), dict(source),
        )  # fmt: skip

    def describe(self) -> str:
        """One line per hand: threshold, hysteresis band and the rates it was chosen with."""
        lines = [f"presence calibration (rule {self.rule}):"]
        for h, name in enumerate(HANDS):
            info = self.hands[h] if h < len(self.hands) else {}
            rates = ", ".join(
                f"{k} {info[k]:.3f}" for k in ("tpr", "fpr", "balanced_accuracy") if info.get(k) is not None
            )
            lines.append(
                f"  {name}: threshold {self.thresholds[h]:.4f} (off {self.off[h]:.4f}, on {self.on[h]:.4f}); "
                f"{info.get('num_present', 0)} present / {info.get('num_absent', 0)} absent windows"
                + (f"; {rates}" if rates else "")
                + f"; {info.get('status', '')}"
            )
        return "\n".join(lines)


def _candidates(scores: np.ndarray) -> np.ndarray:
    """Logit thresholds: midway between consecutive distinct scores, and 1 below / above the extremes."""
    distinct = np.unique(scores)
    mids = 0.5 * (distinct[1:] + distinct[:-1])
    return np.concatenate([[distinct[0] - 1.0], mids, [distinct[-1] + 1.0]])


def _rates(scores: np.ndarray, present: np.ndarray, cand: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """TPR and FPR of ``score >= c`` for every candidate ``c`` (vectorised by sorting)."""
    pos = np.sort(scores[present])
    neg = np.sort(scores[~present])
    tpr = (pos.size - np.searchsorted(pos, cand, side="left")) / max(pos.size, 1)
    fpr = (neg.size - np.searchsorted(neg, cand, side="left")) / max(neg.size, 1)
    return tpr, fpr


def calibrate_presence(
    logits: np.ndarray,
    present: np.ndarray,
    *,
    rule: str = "balanced_accuracy",
    max_false_positive_rate: float = 0.05,
    hysteresis_logit: float = DEFAULT_HYSTERESIS_LOGIT,
    default_threshold: float = 0.5,
    min_balanced_accuracy: float = DEFAULT_MIN_BALANCED_ACCURACY,
    source: Mapping[str, Any] | None = None,
) -> PresenceCalibration:
    """Per-hand presence thresholds from validation windows.

    Args:
        logits: ``(N, 2)`` presence logits ``[left, right]`` (the network's ``presence_logit``); rows with a
            non-finite logit are left out.
        present: ``(N, 2)`` bool ground truth.
        rule: ``"balanced_accuracy"`` or ``"fpr"`` (module docstring).
        max_false_positive_rate: the ``"fpr"`` rule's bound on the absent windows' false-positive rate.
        hysteresis_logit: half-width of the tracker's on / off band around the threshold (logit units, ≥ 0).
        default_threshold: kept (with a ``status`` saying why) for a hand without both present and absent
            windows, where no threshold can be chosen, and (``balanced_accuracy`` rule) for a hand whose best
            balanced accuracy is below ``min_balanced_accuracy``: a presence head that cannot tell present
            from absent windows would otherwise get a threshold fitted to noise (often one that switches the
            hand off nearly always).
        source: recorded as is (checkpoint, data, split).

    Returns:
        A :class:`PresenceCalibration`.

    Raises:
        ValueError: wrong shapes, unknown rule, bounds out of range.
    """
    logits = np.asarray(logits, dtype=np.float64)
    present = np.asarray(present)
    if logits.ndim != 2 or logits.shape[1] != 2 or present.shape != logits.shape:
        raise ValueError(
            "calibrate_presence: logits and present must both be (N, 2), got "
            f"{logits.shape} and {present.shape}"
        )
    if present.dtype != np.bool_:
        if not np.isin(present, (0, 1)).all():
            raise ValueError("calibrate_presence: present must be boolean (or 0/1)")
        present = present.astype(bool)
    if rule not in RULES:
        raise ValueError(f"calibrate_presence: rule must be one of {list(RULES)}, got {rule!r}")
    if not 0.0 <= max_false_positive_rate <= 1.0:
        raise ValueError(
            f"calibrate_presence: max_false_positive_rate must be in [0, 1], got {max_false_positive_rate}"
        )
    if not (math.isfinite(hysteresis_logit) and hysteresis_logit >= 0.0):
        raise ValueError(
            f"calibrate_presence: hysteresis_logit must be finite and >= 0, got {hysteresis_logit}"
        )
    if not 0.0 <= min_balanced_accuracy <= 1.0:
        raise ValueError(
            f"calibrate_presence: min_balanced_accuracy must be in [0, 1], got {min_balanced_accuracy}"
        )
    if not 0.0 < default_threshold < 1.0:
        raise ValueError(f"calibrate_presence: default_threshold must be in (0, 1), got {default_threshold}")
    thresholds, on, off, hands = [], [], [], []
    for h in range(2):
        ok = np.isfinite(logits[:, h])
        scores, labels = logits[ok, h], present[ok, h]
        num_pos, num_neg = int(labels.sum()), int((~labels).sum())
        info: dict[str, Any] = {"hand": HANDS[h], "num_present": num_pos, "num_absent": num_neg}
        if num_pos == 0 or num_neg == 0:
            theta_logit = math.log(default_threshold / (1.0 - default_threshold))
            missing = "absent" if num_neg == 0 else "present"
            info["status"] = f"kept the default {default_threshold}: no {missing} windows to calibrate on"
        else:
            cand = _candidates(scores)
            tpr, fpr = _rates(scores, labels, cand)
            balanced = 0.5 * (tpr + 1.0 - fpr)
            if rule == "balanced_accuracy":
                k = int(np.argmax(balanced))
            else:
                k = int(np.flatnonzero(fpr <= max_false_positive_rate + 1e-12)[0])
            theta_logit = float(cand[k])
            info.update(tpr=float(tpr[k]), fpr=float(fpr[k]), balanced_accuracy=float(balanced[k]))
            info["status"] = "calibrated"
            if rule == "balanced_accuracy" and balanced[k] < min_balanced_accuracy:
                theta_logit = math.log(default_threshold / (1.0 - default_threshold))
                info["status"] = (
                    f"kept the default {default_threshold}: the presence head does not separate present from "
                    f"absent windows (best balanced accuracy {balanced[k]:.3f} < {min_balanced_accuracy})"
                )
        info["threshold_logit"] = theta_logit
        thresholds.append(_sigmoid(theta_logit))
        on.append(_sigmoid(theta_logit + hysteresis_logit))
        off.append(_sigmoid(theta_logit - hysteresis_logit))
        hands.append(info)
    return PresenceCalibration(
        thresholds=(thresholds[0], thresholds[1]),
        on=(on[0], on[1]),
        off=(off[0], off[1]),
        rule=rule,
        max_false_positive_rate=float(max_false_positive_rate) if rule == "fpr" else None,
        hands=tuple(hands),
        source=dict(source or {}),
    )


def calibration_from_hparams(
    hparams: Mapping[str, Any], path: str | os.PathLike[str] | None = None
) -> PresenceCalibration | None:
    """The checkpoint's :class:`PresenceCalibration` (``hyper_parameters.presence_calibration``), or None.

    Raises:
        ValueError: the field is there but malformed (naming the file and the field).
    """
    value = hparams.get(HPARAM_KEY)
    if value is None:
        return None
    where = f"{path}: field 'hyper_parameters.{HPARAM_KEY}'" if path is not None else HPARAM_KEY
    return PresenceCalibration.from_dict(value, where)


def hysteresis_pair(
    value: float | Sequence[float] | None, default: float, name: str
) -> float | tuple[float, float]:
    """A tracker threshold: a probability for both hands, or ``[left, right]`` (None: ``default``)."""
    if value is None:
        return float(default)
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    seq = list(value)
    if len(seq) != 2 or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in seq):
        raise ValueError(f"{name}: expected a probability or two (left, right), got {value!r}")
    return float(seq[0]), float(seq[1])
