"""Evaluation pictures: precision-recall curves and the confusion matrix, as PNG."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use('Agg')  # files only: no display on robots and CI
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def save_pr_curves(curves: dict[str, list[float]], per_class: dict[str, dict], path: str | Path,
                   title: str = '') -> Path:
    """One precision-recall curve (IoU 0.5) per class, its AP@0.5 in the legend."""
    figure, axes = plt.subplots(figsize=(6.4, 4.8), dpi=120)
    recall = np.linspace(0, 1, 101)
    for name, precision in curves.items():
        axes.plot(recall, precision, linewidth=1.5, label=f"{name}: AP@0.5 {per_class[name]['ap50']:.3f}")
    if curves:
        mean = np.mean([curves[name] for name in curves], 0)
        map50 = np.mean([v['ap50'] for v in per_class.values()])
        axes.plot(recall, mean, 'k', linewidth=2.5, label=f'all classes: mAP@0.5 {map50:.3f}')
    axes.set(xlabel='recall', ylabel='precision', xlim=(0, 1), ylim=(0, 1.02))
    axes.set_title(title or 'precision-recall at IoU 0.5', fontsize=10)
    axes.grid(alpha=0.3)
    axes.legend(loc='lower left', fontsize=8)
    figure.tight_layout()
    figure.savefig(path)
    plt.close(figure)
    return Path(path)


def save_confusion_matrix(matrix: np.ndarray, class_names: tuple[str, ...], path: str | Path,
                          title: str = '') -> Path:
    """Counts with each true class's column normalised to 1 for the colour; the count written in."""
    labels = [*class_names, 'background']
    column_share = matrix / np.maximum(matrix.sum(0, keepdims=True), 1)
    size = 1.6 + 0.75 * len(labels)
    figure, axes = plt.subplots(figsize=(size + 1.2, size), dpi=120)
    image = axes.imshow(column_share, cmap='Blues', vmin=0, vmax=1)
    for row in range(matrix.shape[0]):
        for column in range(matrix.shape[1]):
            if matrix[row, column]:
                axes.text(column, row, str(matrix[row, column]), ha='center', va='center', fontsize=8,
                          color='white' if column_share[row, column] > 0.5 else 'black')
    axes.set_xticks(range(len(labels)), labels, rotation=45, ha='right', fontsize=8)
    axes.set_yticks(range(len(labels)), labels, fontsize=8)
    axes.set(xlabel='true', ylabel='predicted')
    axes.set_title(title or 'confusion matrix', fontsize=10)
    figure.colorbar(image, ax=axes, fraction=0.046)
    figure.tight_layout()
    figure.savefig(path)
    plt.close(figure)
    return Path(path)
