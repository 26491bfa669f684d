"""The live gait diagram: per leg a bar, support dark and transfer pale, over the last and the next gait
period around the frame shown, with a red "now" line in the middle; drawn as an RGB image with NumPy
(the page shows it with viser's `gui.add_image`: one small PNG a refresh, no plotting library).

    img = diagram(outlook, t_s)      # (n_legs * ROW_PX, WIDTH_PX, 3) uint8, leg i in row i

The legs' timing is the engine's `Outlook` (locomotion/outlook.py: its transfers over [t − 2P, t + P]
around the engine's frame, which runs ahead of the frame shown); a time it does not cover is grey.
"""

from __future__ import annotations

import numpy as np

from ..locomotion.outlook import Outlook

WIDTH_PX = 360
ROW_PX = 14
ROW_GAP_PX = 3
SUPPORT_RGB = (60, 60, 60)
TRANSFER_RGB = (190, 210, 240)
UNKNOWN_RGB = (170, 170, 170)
NOW_RGB = (220, 30, 30)
NOW_PX = 2


def column_times(t_s: float, period_s: float, width_px: int = WIDTH_PX) -> np.ndarray:
    """(width_px,) the time (s) at each column's centre: t_s − period_s … t_s + period_s."""
    return t_s + ((np.arange(width_px) + 0.5) / width_px * 2.0 - 1.0) * period_s


def diagram(outlook: Outlook, t_s: float, width_px: int = WIDTH_PX, row_px: int = ROW_PX) -> np.ndarray:
    """The diagram at time `t_s` (s, the frame shown): (n_legs · row_px, width_px, 3) uint8."""
    P = outlook.period_s
    times = column_times(t_s, P, width_px)
    known = (times >= outlook.t_s - 2.0 * P) & (times <= outlook.t_s + P)
    img = np.full((len(outlook.transfers) * row_px, width_px, 3), 255, dtype=np.uint8)
    for i, tr in enumerate(outlook.transfers):
        swing = np.any((times[:, None] >= tr[:, 0]) & (times[:, None] < tr[:, 1]), axis=1)
        row = np.where(np.asarray(swing)[:, None], TRANSFER_RGB, SUPPORT_RGB)
        row[~known] = UNKNOWN_RGB
        img[i * row_px:(i + 1) * row_px - ROW_GAP_PX] = row[None].astype(np.uint8)
    mid = width_px // 2
    img[:, mid - NOW_PX // 2:mid - NOW_PX // 2 + NOW_PX] = NOW_RGB
    return img
