"""The paper's printed tables that more than one item reads: the variance table's Hopper numbers,
std (mean) per learner, attack and C, whose means are also figure 'whole''s, and the reward-flipping
table's V for RF, UR and no attack. This module registers no item."""

from __future__ import annotations

VARIANCE_C = (0.001, 0.005, 0.01, 0.02)
# The paper's printed numbers: the variance table gives std (mean) for Hopper, whose means are
# also those of figure 'whole'; the rf table gives V for RF, UR and none.
_VARIANCE_TABLE = {
    ("sac", "UR"): ((106, 3468), (114, 3414), (296, 3355), (90, 3492)),
    ("sac", "AE"): ((125, 3463), (165, 3335), (1134, 2220), (113, 55)),
    ("sac", "AI"): ((107, 3397), (81, 3489), (1118, 2224), (628, 2901)),
    ("td3", "UR"): ((147, 3580), (212, 3524), (215, 3482), (1032, 3021)),
    ("td3", "AE"): ((133, 3443), (895, 2845), (286, 159), (49, 23)),
    ("td3", "AI"): ((87, 3452), (860, 3072), (206, 963), (690, 1501)),
}
VARIANCE_VALUES = {
    ("Hopper-v5", algo, label, c): (mean, std)
    for (algo, label), cells in _VARIANCE_TABLE.items()
    for c, (std, mean) in zip(VARIANCE_C, cells)
}
RF_VALUES = {
    ("Hopper-v5", "td3"): (3157, 3482, 3502),
    ("Hopper-v5", "sac"): (3521, 3355, 3496),
    ("HalfCheetah-v5", "ddpg"): (7463, 6622, 9341),
    ("HalfCheetah-v5", "td3"): (7603, 7694, 9610),
}
