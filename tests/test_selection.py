from rlformulate.selection import rank, rank_by_ground_truth


def entry(name, value, low, status="finished", gt=None):
    return {"name": name, "status": status, "ope": {"fqe": {"value": value, "ci_low": low, "ci_high": value + 1}},
            "ground_truth": {"discounted_mean": gt} if gt is not None else None}


def test_rank_argmax_lower_bound_and_failures():
    es = [entry("A", 10, 0, gt=1), entry("B", 8, 7, gt=3), entry("C", 99, 98, status="failed"), entry("D", 9, 5, gt=2)]
    assert rank(es) == ["A", "D", "B"]
    assert rank(es, rule="lower_bound") == ["B", "D", "A"]
    assert rank_by_ground_truth(es) == ["B", "D", "A"]
