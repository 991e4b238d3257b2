import pytest

from components import parameters as P
from components.pressure_valve import SPECS, default_parameters


def test_every_paper_section_loads_with_matching_units():
    for paper in ("cho2001", "kim1992"):
        data = P.load_paper(paper)
        assert data
        for section, entries in data.items():
            for name, entry in entries.items():
                assert entry.source.strip(), f"{paper} [{section}] {name} has no source"


def test_unit_mismatch_is_refused(tmp_path, monkeypatch):
    text = (P.PARAM_DIR / "cho2001.toml").read_text().replace(
        'spool_diameter        = { value = 14.0e-3, unit = "m"', 'spool_diameter        = { value = 14.0, unit = "mm"')
    (tmp_path / "cho2001.toml").write_text(text)
    monkeypatch.setattr(P, "PARAM_DIR", tmp_path)
    P.reload_parameter_files()       # the files are read once at import (an FMU's folder may vanish)
    try:
        with pytest.raises(P.ParameterError, match="spool_diameter is given in 'mm'"):
            P.paper_values("cho2001", "pressure_valve", SPECS)
    finally:
        monkeypatch.undo()
        P.reload_parameter_files()


@pytest.mark.parametrize("name, value, text", [
    ("spool_mass", 0.0, "spool_mass = 0 kg is out of range: must be > 0 kg"),
    ("discharge_coefficient", 1.3, "must be <= 1"),
    ("underlap", float("nan"), "not finite"),
    ("supply_pressure", "abc", "not a number"),
])
def test_bad_values_name_parameter_value_and_unit(name, value, text):
    with pytest.raises(P.ParameterError, match=text):
        default_parameters(**{name: value})


def test_unknown_parameter_lists_valid_names():
    with pytest.raises(P.ParameterError, match="valid: .*spool_mass"):
        default_parameters(bogus=1.0)
