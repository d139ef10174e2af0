"""A formation/world_estimate message as the summary keeps it (ROS-free).

The controller sends its estimate as a Float64MultiArray whose ``layout.dim`` labels name
the values (``time_s``, the masses in kg, the tension scales and biases in N, their
deviations, ``updates``). The recorder keeps the last one it received, label by label.
"""

from __future__ import annotations

from typing import Sequence


def labelled_estimate(labels: Sequence[str], values: Sequence[float]) -> dict[str, float]:
    """Return a world estimate's values by label, in the message's order.

    Raises
    ------
    ValueError
        If the labels and values differ in number, there are none, or a label is empty
        or given twice.
    """
    labels, values = list(labels), list(values)
    if len(labels) != len(values):
        raise ValueError(f'{len(labels)} labels for {len(values)} values')
    if not labels:
        raise ValueError('no values')
    if not all(labels):
        raise ValueError('a value without a label')
    repeated = sorted({label for label in labels if labels.count(label) > 1})
    if repeated:
        raise ValueError(f'labels given twice: {", ".join(repeated)}')
    return {label: float(value) for label, value in zip(labels, values)}
