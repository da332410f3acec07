"""benchmarks/analyses/value_foresight.py: the cases past the horizon and the AUROC that scores the value on them."""


import numpy as np
from script_loader import load_script

value_foresight = load_script("value_foresight")


def test_auroc_is_the_chance_a_positive_outscores_a_negative_with_ties_at_half():
    auroc = value_foresight.auroc
    assert auroc(np.array([3.0, 4.0]), np.array([1.0, 2.0])) == 1.0
    assert auroc(np.array([1.0, 2.0]), np.array([3.0, 4.0])) == 0.0
    assert auroc(np.array([1.0, 1.0]), np.array([1.0, 1.0, 1.0])) == 0.5
    assert auroc(np.array([2.0, 0.0]), np.array([1.0])) == 0.5
    assert np.isnan(auroc(np.array([]), np.array([1.0])))
    rng = np.random.default_rng(0)
    a, b = rng.normal(1, 1, 400), rng.normal(0, 1, 300)
    assert abs(auroc(a, b) - (a[:, None] > b[None]).mean()) < 1e-12  # continuous: the pairwise count


def test_a_case_stays_on_the_road_through_the_horizon_and_is_doomed_by_what_follows():
    # frames 0-4 on the road, 5-7 all wheels off, 8-17 on; one wheel off at 10
    grass = np.array([0] * 5 + [4] * 3 + [0] * 10)
    grass[10] = 1
    doomed, safe = value_foresight.cases(grass, horizon=2, beyond=3)
    assert doomed.tolist() == [0, 1, 2]  # the departure at 5 is 3-5 frames ahead: past the horizon
    assert safe.tolist() == [8, 9, 11, 12]  # 3 and 4 leave within the horizon; 10 touches the grass
