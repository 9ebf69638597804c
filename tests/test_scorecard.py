import json

import pytest

from dynlcd import book, scorecard


def test_claim_validates_status_and_why():
    with pytest.raises(ValueError, match="status"):
        scorecard.Claim("001", "x", "1", "2", "d", "s", "maybe")
    with pytest.raises(ValueError, match="why"):
        scorecard.Claim("001", "x", "1", "2", "d", "s", "differs")
    with pytest.raises(ValueError, match="paper"):
        scorecard.Claim("003", "x", "1", "2", "d", "s", "reproduced")


def test_claims_round_trip_through_an_executed_notebook(tmp_path):
    src = tmp_path / "nb.ipynb"
    cells = [
        "from dynlcd import scorecard",
        "x = 1",
        "scorecard.claim('002', 'Table II, ROMS', paper_value=0.5, ours=0.41234, data='Nordland', "
        "settings='smoke', status='differs', why='other subset')",
    ]
    nb = {
        "cells": [
            {"cell_type": "code", "execution_count": None, "id": f"c{i}",
             "metadata": {"tags": ["parameters"]} if i == 1 else {}, "outputs": [], "source": s}
            for i, s in enumerate(cells)
        ],
        "metadata": {"kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"}},
        "nbformat": 4, "nbformat_minor": 5,
    }
    src.write_text(json.dumps(nb))
    res = book.execute_notebook(tmp_path, src.relative_to(tmp_path), tmp_path / "out", {})
    assert res.ok, res.error
    (c,) = scorecard.collect([res.output])
    assert (c.paper, c.item, c.paper_value, c.ours, c.status, c.notebook) == (
        "002", "Table II, ROMS", "0.5", "0.4123", "differs", "nb")


def test_inventory_loads_and_finds_unmeasured(tmp_path, project_root):
    inv = scorecard.load_inventory(project_root / "book" / "claims.yml")
    assert len(inv) > 30 and {e["paper"] for e in inv} == {"001", "002", "004"}
    measured = [scorecard.Claim("002", "Theorem 1 (monotone decrease)", "x", "y", "d", "s", "reproduced"),
                scorecard.Claim("001", "Theorem 1 (wrong paper)", "x", "y", "d", "s", "reproduced")]
    left = scorecard.unmeasured(inv, measured)
    assert not any(e["paper"] == "002" and e["match"] == "^Theorem 1" for e in left)
    assert len(left) == len(inv) - 1


def test_inventory_rejects_bad_entries(tmp_path):
    bad = tmp_path / "claims.yml"
    bad.write_text("- {paper: '001', item: x, paper_value: y, match: '('}\n")
    with pytest.raises(ValueError, match="bad match pattern"):
        scorecard.load_inventory(bad)
    bad.write_text("- {paper: '001', item: x}\n")
    with pytest.raises(ValueError, match="lacks"):
        scorecard.load_inventory(bad)
