"""The subject profiles of scenarios/subjects.toml follow the FIM-deficit map of
orchestrator/experiments/data/paper_a.toml, the one place that says how a deficit
d = 126 - FIM gives a subject's human_hand parameters."""
from __future__ import annotations

import pytest

from orchestrator.experiments.experiment import paper_data
from orchestrator.experiments.profiles import FIM_DEFICIT, FIM_MAX, deficit_maps, deficit_profile
from orchestrator.experiments.subjects import load_subjects

MAPS = paper_data()["profile_maps"]
SUBJECTS = load_subjects()


@pytest.mark.parametrize("name", list(SUBJECTS))
def test_each_subject_is_the_fim_deficit_map_at_its_deficit(name):
    subject = SUBJECTS[name]
    d = FIM_MAX - subject["fim"]
    assert 1 <= d <= 10  # paper A's subjects: FIM 116-125
    expected = deficit_profile(MAPS, d)
    own = subject["human_hand"]
    assert set(expected) <= set(own)
    for parameter, value in expected.items():
        # the file prints each value to its last decimal; the map computes it in binary
        assert own[parameter] == pytest.approx(value, rel=1e-12, abs=1e-15), parameter
        step = deficit_maps(MAPS)[FIM_DEFICIT][parameter][2]
        if step is not None:  # where a sweep rounds the map, the file holds the rounded value exactly
            assert own[parameter] == float(f"{round(value / step) * step:.12g}"), parameter


def test_the_map_says_what_the_sweeps_set():
    """The deficit maps offered to sweeps are the file's, in its parameter order."""
    from orchestrator.experiments.extension import PaperExperiments
    offered = PaperExperiments().parameter_maps()
    assert list(offered) == [FIM_DEFICIT]
    assert list(offered[FIM_DEFICIT]) == list(MAPS[FIM_DEFICIT]["linear"])
    assert offered[FIM_DEFICIT]["visual_delay"] == (0.110, 0.005, 0.001)
