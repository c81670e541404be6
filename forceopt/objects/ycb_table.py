"""The paper's 8 YCB objects: real masses and approximate dimensions (DESIGN.md §6).

Masses are the YCB paper's; dimensions (m) are the approximate bounding extents used to size the
procedural stand-ins, in each stand-in's assembly axes (x, y, z). Where DESIGN.md gives fewer than
three numbers the rest are our assumptions, marked in the comments.
"""

from __future__ import annotations

YCB_OBJECTS: tuple[str, ...] = (
    "019_pitcher_base", "021_bleach_cleanser", "027_skillet", "035_power_drill",
    "048_hammer", "072-a_toy_airplane", "005_tomato_soup_can", "006_mustard_bottle",
)

YCB_MASSES_KG: dict[str, float] = {
    "019_pitcher_base": 0.178,
    "021_bleach_cleanser": 1.131,
    "027_skillet": 0.950,
    "035_power_drill": 0.895,
    "048_hammer": 0.665,
    "072-a_toy_airplane": 0.570,
    "005_tomato_soup_can": 0.349,
    "006_mustard_bottle": 0.603,
}

YCB_EXTENTS_M: dict[str, tuple[float, float, float]] = {
    # Ø108 × 235 body; x adds the handle (~60 mm) and spout (~20 mm): assumption
    "019_pitcher_base": (0.185, 0.108, 0.235),
    "021_bleach_cleanser": (0.102, 0.068, 0.251),
    # Ø~270 pan; x adds a ~200 mm handle and the height (~50 mm) is an assumption
    "027_skillet": (0.465, 0.270, 0.050),
    "035_power_drill": (0.184, 0.057, 0.187),
    # ~330 long; head length (~140 mm) and width (~34 mm) are assumptions
    "048_hammer": (0.140, 0.034, 0.330),
    "072-a_toy_airplane": (0.270, 0.280, 0.170),
    "005_tomato_soup_can": (0.067, 0.067, 0.102),
    "006_mustard_bottle": (0.096, 0.058, 0.191),
}
