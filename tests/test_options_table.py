"""The options have one source of truth: the native field tables (``_core._option_fields()``, read off the C++
structs RansacOptions and FilterOptions, which the binding parses by). The Python dataclass, the binding's known
keys and _NativeOptions' fields must agree with them."""
import math

import pytest

import nefsac
from nefsac import _core
from nefsac import options as opts

NATIVE = {f["name"]: f for f in _core._option_fields()}


def test_the_flat_keywords_are_the_native_fields_plus_the_python_ones():
    assert set(opts.FLAT_NAMES) - set(opts._PYTHON_ONLY) == set(NATIVE)
    # the same order, so that the docs and repr read as the structs
    assert [n for n in opts.FLAT_NAMES if n in NATIVE] == list(NATIVE)


def test_the_groups_nest_every_native_field_at_most_once():
    seen = [flat for fields in opts.GROUPS.values() for flat in fields.values()]
    assert len(seen) == len(set(seen)) and set(seen) <= set(NATIVE)
    top = [n for n in opts.FLAT_NAMES if n not in seen]
    assert top == ["threshold", "confidence", "min_iterations", "max_iterations", "seed", "sampler", "score",
                   "degensac", "prosac_growth_max_samples", "significance", "selection"]
    for group, fields in opts.GROUPS.items():  # a group's class documents each field with its flat keyword
        doc = getattr(nefsac, type(getattr(nefsac.RansacOptions(), group)).__name__).__doc__
        for field, flat in fields.items():
            assert f"{field} [``{flat}``]" in doc, (group, field)


def test_defaults_are_the_native_defaults():
    o = nefsac.RansacOptions().to_dict()
    for name, nf in NATIVE.items():
        d = o[name]
        if name == "filter_cascade":  # None (the model's recommendation) is the native 0
            assert d is None and nf["default"] == 0.0
            continue
        assert d == nf["default"] and type(d) is type(nf["default"]), (name, d, nf["default"])


def test_native_options_expose_every_field_with_the_parsed_value():
    o = nefsac.RansacOptions(threshold=2.5, sampler="uniform", filter_precision="auto", max_iterations=1234,
                             filter_guided=False, filter_cascade=0.5)
    n = _core._NativeOptions(o._native())
    for name in NATIVE:
        want = o.to_dict()[name]
        got = getattr(n, name)
        assert got == want, (name, got, want)


def test_every_range_and_choice_is_enforced_on_both_sides():
    for name, nf in NATIVE.items():
        if nf["kind"] == "choice":
            with pytest.raises(ValueError, match=name):
                nefsac.RansacOptions(**{name: "no-such-value"})
            with pytest.raises(ValueError, match=f"options.{name}"):
                _core._NativeOptions({name: "no-such-value"})
            for c in nf["choices"]:
                _core._NativeOptions({name: c})
        elif nf["kind"] != "bool" and name != "filter_cascade":
            lo = nf["lo"]
            bad = lo if nf["lo_open"] else lo - 1
            v = float(bad) if nf["kind"] == "float" else int(bad)
            if nf["kind"] == "uint64" and v < 0:
                continue  # an unsigned field takes no negative number at all
            with pytest.raises(ValueError, match=name):
                nefsac.RansacOptions(**{name: v})
            with pytest.raises(ValueError, match=f"options.{name}"):
                _core._NativeOptions({name: v})
            if math.isfinite(nf["hi"]) and nf["hi"] < 1e300:
                hb = nf["hi"] if nf["hi_open"] else nf["hi"] + 1
                hv = float(hb) if nf["kind"] == "float" else int(hb)
                with pytest.raises(ValueError, match=name):
                    nefsac.RansacOptions(**{name: hv})
                with pytest.raises(ValueError, match=f"options.{name}"):
                    _core._NativeOptions({name: hv})


def test_unknown_option_names_the_nearest():
    with pytest.raises(ValueError, match=r"unknown option.*did you mean 'threshold'"):
        nefsac.RansacOptions(treshold=1.0)
    with pytest.raises(ValueError, match=r"did you mean 'filter_keep'"):
        nefsac.RansacOptions().replace(filter_kep=3)
    with pytest.raises(ValueError, match=r"unknown option 'max_iteration'; did you mean 'max_iterations'"):
        _core._NativeOptions({"max_iteration": 3})
    with pytest.raises(ValueError, match=r"unknown option 'zzz'$"):
        _core._NativeOptions({"zzz": 3})
