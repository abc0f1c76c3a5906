"""The paper's Table 1 as data: mean ± std eval return over 5 seeds with 10 demonstrations.

Source: Liu et al., "Visual Imitation Learning with Patch Rewards", ICLR 2023, Table 1
("Averaged returns on 7 DMC tasks at 500K and 1M environment steps"). BC is offline; the paper
reports its asymptotic value in both rows. Typed in by hand from the paper's text.
"""

from __future__ import annotations

SOURCE = "Liu et al., ICLR 2023, Table 1 (10 demos, 5 seeds)"

#: column order of the paper's table -> our method names
METHODS = ("patchail", "patchail-w", "patchail-b", "shared-enc", "indep-enc", "bc")
_ROWS_500K = {
    "cartpole_swingup": [(838, 14), (784, 15), (811, 23), (729, 40), (693, 54), (521, 120)],
    "cheetah_run": [(413, 16), (409, 29), (415, 30), (533, 34), (335, 23), (185, 49)],
    "finger_spin": [(850, 32), (871, 25), (839, 23), (777, 48), (547, 51), (284, 120)],
    "hopper_stand": [(235, 128), (430, 99), (207, 107), (206, 89), (729, 38), (386, 72)],
    "walker_stand": [(896, 38), (902, 34), (900, 39), (881, 15), (865, 20), (496, 70)],
    "walker_walk": [(521, 103), (513, 117), (542, 60), (200, 5), (455, 92), (566, 110)],
    "quadruped_run": [(230, 38), (239, 43), (273, 17), (220, 33), (265, 34), (277, 58)],
}
_ROWS_1M = {
    "cartpole_swingup": [(854, 2), (844, 9), (833, 25), (844, 3), (367, 97), (521, 120)],
    "cheetah_run": [(654, 24), (681, 21), (691, 15), (646, 19), (791, 13), (185, 49)],
    "finger_spin": [(875, 38), (855, 33), (943, 7), (826, 71), (110, 54), (284, 120)],
    "hopper_stand": [(781, 37), (693, 47), (803, 19), (676, 130), (762, 20), (386, 72)],
    "walker_stand": [(916, 41), (973, 2), (972, 2), (886, 27), (824, 25), (496, 70)],
    "walker_walk": [(956, 3), (951, 3), (960, 2), (952, 2), (945, 5), (566, 110)],
    "quadruped_run": [(406, 14), (423, 9), (416, 8), (331, 33), (354, 34), (277, 58)],
}
EXPERT = {"cartpole_swingup": (859, 0), "cheetah_run": (890, 19), "finger_spin": (976, 9), "hopper_stand": (939, 9),
          "walker_stand": (970, 20), "walker_walk": (961, 18), "quadruped_run": (547, 136)}

#: {(task, method, frames): (mean, std)}
PAPER: dict[tuple[str, str, int], tuple[float, float]] = {}
for _frames, _rows in ((500_000, _ROWS_500K), (1_000_000, _ROWS_1M)):
    for _task, _cells in _rows.items():
        for _method, _cell in zip(METHODS, _cells):
            PAPER[_task, _method, _frames] = _cell


def paper_value(task: str, method: str, frames: int) -> tuple[float, float] | None:
    """The paper's ``(mean, std)`` for a cell, or None where the paper has no such cell."""
    return PAPER.get((task, method, int(frames)))
