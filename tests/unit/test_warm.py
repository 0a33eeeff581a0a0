"""`python -m services.warm`: the stamp says when the numba caches are current."""

import re

from services import warm


def test_warm_compiles_every_module_and_stamps(tmp_path):
    stamp = tmp_path / "stamp"
    assert not warm.up_to_date(stamp)
    assert warm.main(["--stamp", str(stamp)]) == 0
    assert all(warm.cached(m) for m in warm.MODULES)  # an index next to every compiled source
    assert stamp.read_text().strip() == warm.fingerprint()
    assert warm.up_to_date(stamp)  # the next `make setup` imports no numba


def test_a_changed_fingerprint_warms_again(tmp_path):
    stamp = tmp_path / "stamp"
    stamp.write_text("0123456789abcdef\n")  # what a source edited since the last run leaves
    assert not warm.up_to_date(stamp)


def test_every_compiled_module_is_listed():
    found = sorted(
        str(p.relative_to(warm.ROOT).with_suffix("")).replace("/", ".")
        for d in ("services", "common")
        for p in (warm.ROOT / d).rglob("*.py")
        if re.search(r"^@njit", p.read_text(), re.M)
    )
    assert found == sorted(warm.MODULES)
