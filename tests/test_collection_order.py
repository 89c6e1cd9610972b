"""The longest-first order of ``make test`` (tests/conftest.py) names files that exist, and is what pytest collects."""

from pathlib import Path

from tests.conftest import LONGEST_FIRST

ROOT = Path(__file__).resolve().parents[1]


def test_every_longest_first_file_exists():
    missing = [name for name in LONGEST_FIRST if not (ROOT / name).is_file()]
    assert not missing, f"renamed or removed test files still listed in tests/conftest.py LONGEST_FIRST: {missing}"


def test_the_longest_files_are_collected_first(request):
    files = list(dict.fromkeys(Path(str(item.fspath)).resolve().relative_to(ROOT).as_posix()
                               for item in request.session.items))
    if len(files) > len(LONGEST_FIRST):  # the whole suite (not a single file run alone)
        assert files[:len(LONGEST_FIRST)] == list(LONGEST_FIRST)
