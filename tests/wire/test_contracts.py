"""Contract tables: round trip, the published table, errors that name the file and field."""

import json

import pytest

from wire.contracts import ContractError, ContractTable, published_svo_table, read_contracts


def test_round_trip(tmp_path):
    table = published_svo_table()
    path = tmp_path / "c.json"
    table.write(path)
    back = read_contracts(path)
    assert back == table
    assert json.loads(path.read_text())["schema"] == "logicflight.contracts"
    assert [s.setting for s in back.admissible()] == ["50", "100", "150", "200"]
    assert back.settings[0].cost(0.05) == pytest.approx(0.778)


def test_cost_without_power_is_the_cpu_share():
    table = published_svo_table()
    s = table.settings[1].model_copy(update={"power_w": None})
    assert s.cost(0.05) == pytest.approx(0.030 / 0.05)


def test_admissible_respects_the_period():
    assert [s.setting for s in published_svo_table(control_period_s=0.033).admissible()] == ["50", "100"]


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d.update(schema="other"), "schema must be"),
    (lambda d: d.update(version=7), "version 7 is not supported"),
    (lambda d: d["settings"][0].pop("error_m"), "settings.0.error_m"),
    (lambda d: d["settings"][1].update(sigma_m=[0.1, -1, 0.1]), "settings.1.sigma_m"),
    (lambda d: d["settings"][1].update(setting="50"), "unique"),
    (lambda d: d.update(settings=[]), "settings"),
])
def test_bad_tables_name_the_field(tmp_path, mutate, message):
    data = published_svo_table().dump()
    mutate(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ContractError, match=message) as err:
        read_contracts(path)
    assert "bad.json" in str(err.value)


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(ContractError, match="no such contract table"):
        read_contracts(tmp_path / "none.json")
    (tmp_path / "x.json").write_text("{not json")
    with pytest.raises(ContractError, match="not a JSON contract table"):
        read_contracts(tmp_path / "x.json")
    assert isinstance(ContractTable.model_validate(published_svo_table().dump()), ContractTable)
