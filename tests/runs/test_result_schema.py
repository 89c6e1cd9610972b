"""Issue 18, item 7: the result schema lives in the repo, and no test skips validation without it."""

import json
import re
from pathlib import Path

import jsonschema

ROOT = Path(__file__).resolve().parents[2]
SCHEMA = ROOT / "tests/fixtures/result.schema.json"


def test_the_result_schema_is_the_repos_own_and_is_a_valid_schema():
    schema = json.loads(SCHEMA.read_text())
    jsonschema.validators.validator_for(schema).check_schema(schema)
    assert {"study", "kind", "dataset", "mlflow", "candidates", "ranking", "selected"} <= set(schema.get("required", []))


def test_no_test_reads_the_schema_from_outside_the_repo_or_skips_without_it():
    offenders = []
    for path in sorted((ROOT / "tests").rglob("*.py")):
        if path == Path(__file__).resolve():
            continue
        text = path.read_text()
        if re.search(r"shared/result\.schema\.json", text) or re.search(r"if SCHEMA(_PATH)?\b", text):
            offenders.append(str(path.relative_to(ROOT)))
    assert offenders == []
