"""Classification metrics of a reward function: per-goal and macro F1, precision and recall."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class ClassificationMetrics(NamedTuple):
    """Macro-averaged binary classification scores over goals."""

    f1: float
    precision: float
    recall: float


def per_goal_metrics(predictions: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """F1, precision and recall of each goal (column), ignoring unlabelled cells.

    :param predictions: (n_states, n_goals) bool, predicted to hold
    :param labels: (n_states, n_goals) int in {+1, -1, 0}: holds, does not hold, unknown
    :return: three (n_goals,) arrays; NaN for goals without a labelled positive; a goal never
        predicted positive has precision 0
    """
    predictions, labels = np.asarray(predictions, dtype=bool), np.asarray(labels)
    if predictions.ndim != 2 or predictions.shape != labels.shape:
        raise ValueError(f"predictions and labels must be 2-D of the same shape, got {predictions.shape} and {labels.shape}")
    if not np.isin(labels, (-1, 0, 1)).all():
        raise ValueError(f"labels must be +1, -1 or 0, got values {np.unique(labels).tolist()}")
    true_pos = np.sum(predictions & (labels == 1), axis=0)
    false_pos = np.sum(predictions & (labels == -1), axis=0)
    false_neg = np.sum(~predictions & (labels == 1), axis=0)
    has_positive = (true_pos + false_neg) > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        f1 = np.where(has_positive, 2 * true_pos / (2 * true_pos + false_pos + false_neg), np.nan)
        precision = np.where(true_pos + false_pos > 0, true_pos / (true_pos + false_pos), 0.0)
        recall = true_pos / (true_pos + false_neg)
    return f1, np.where(has_positive, precision, np.nan), recall


def macro_f1(predictions: np.ndarray, labels: np.ndarray) -> ClassificationMetrics:
    """Macro F1, precision and recall: per-goal scores averaged over goals with a labelled positive.

    :param predictions: (n_states, n_goals) bool, predicted to hold
    :param labels: (n_states, n_goals) int in {+1, -1, 0}; 0 cells are ignored
    :return: the three averages; NaN when no goal has a labelled positive
    """
    f1, precision, recall = per_goal_metrics(predictions, labels)
    if np.isnan(f1).all():
        return ClassificationMetrics(float("nan"), float("nan"), float("nan"))
    return ClassificationMetrics(float(np.nanmean(f1)), float(np.nanmean(precision)), float(np.nanmean(recall)))
