"""Workload conditions, OpenMATB's difficulty mapping and the session plan."""

import numpy as np
import pytest

from rlformulate.envs.matb.schedule import (
    COMM_SLOT_S,
    CONDITIONS,
    SYSMON_SLOT_S,
    parse_schedule,
    plan_session,
)


def test_condition_difficulties_and_rates_per_block():
    assert {k: c.difficulty for k, c in CONDITIONS.items()} == {"UL": 0.25, "NL": 0.55, "OL": 0.85}
    table = {k: (c.n_sysmon_failures(450), c.n_comm_prompts(450), c.n_pump_failures(450)) for k, c in CONDITIONS.items()}
    assert table == {"UL": (10, 0, 1), "NL": (22, 17, 3), "OL": (34, 27, 5)}
    assert [c.target_proportion for c in CONDITIONS.values()] == pytest.approx([0.75, 0.45, 0.15])


def test_default_schedule_is_the_study_session():
    blocks = parse_schedule()
    assert [b.condition.name for b in blocks] == ["OL", "UL", "OL", "NL", "UL", "NL", "OL"]
    assert [b.duration_s for b in blocks] == [450.0] * 7 and blocks[-1].end_s == 3150.0


def test_schedule_forms_and_errors():
    blocks = parse_schedule(["underload", ("OL", 60), {"condition": "normal", "duration_s": 30}], block_s=120)
    assert [(b.condition.name, b.start_s, b.duration_s) for b in blocks] == [
        ("UL", 0.0, 120.0), ("OL", 120.0, 60.0), ("NL", 180.0, 30.0)]
    with pytest.raises(ValueError, match=r"schedule\[1\]: unknown workload condition 'XL'"):
        parse_schedule(["OL", "XL"])
    with pytest.raises(ValueError, match="multiple of 5"):
        parse_schedule([("OL", 7)])
    with pytest.raises(ValueError, match="empty"):
        parse_schedule([])


def test_plan_events_fit_their_blocks_without_overlap():
    blocks = parse_schedule()
    plan = plan_session(blocks, np.random.default_rng(0))
    for b in blocks:
        c = b.condition
        lights = [t for t, g in plan.sysmon if g >= 4 and b.start_s <= t < b.end_s]
        scales = [t for t, g in plan.sysmon if g < 4 and b.start_s <= t < b.end_s]
        prompts = [p for p in plan.comm if b.start_s <= p[0] < b.end_s]
        assert len(lights) == len(scales) == c.n_sysmon_failures(b.duration_s)
        assert len(prompts) == c.n_comm_prompts(b.duration_s)
        for onsets, slot in ((lights, SYSMON_SLOT_S), (scales, SYSMON_SLOT_S), ([p[0] for p in prompts], COMM_SLOT_S)):
            assert all(np.diff(onsets) >= slot - 0.2 - 1e-9)
            assert all(t + slot <= b.end_s + 0.2 for t in onsets)
        if prompts:
            own = sum(p[1] for p in prompts)
            assert abs(own - len(prompts) / 2) <= 1  # about half for the own callsign
            assert all(50 <= p[3] <= 60 for p in prompts)
    assert all(abs(t * 5 - round(t * 5)) < 1e-9 for t, _ in plan.sysmon)  # on the 200 ms grid
    assert not [p for p in plan.comm if plan.block_at(p[0]).condition.name == "UL"]  # none in underload
