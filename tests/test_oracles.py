"""The stored oracles (tests/oracle_data) against a recomputation, and their command."""

import numpy as np
import oracles
import pytest


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(oracles.ORACLES))
def test_the_stored_oracle_matches_a_recomputation(name):
    """Recomputed here from the stored inputs' source, the oracle gives the stored
    inputs exactly and the stored outputs to its tolerance (tests/oracles.ORACLES)."""
    _, rtol, atol = oracles.ORACLES[name]
    stored_in, stored_out = oracles.stored_oracle(name)
    new_in, new_out = oracles.compute_oracle(name)
    assert set(new_in) == set(stored_in) and set(new_out) == set(stored_out)
    for key, value in new_in.items():
        np.testing.assert_array_equal(stored_in[key], value, err_msg=key)
    for key, value in new_out.items():
        np.testing.assert_allclose(stored_out[key], value, rtol=rtol, atol=atol, err_msg=key)


def test_every_oracle_is_stored_and_unknown_names_are_refused(capsys):
    for name in oracles.ORACLES:
        inputs, outputs = oracles.stored_oracle(name)
        assert inputs and outputs
    with pytest.raises(ValueError, match="unknown oracle 'nope'"):
        oracles.compute_oracle("nope")
    assert oracles.main([]) == 0
    listed = capsys.readouterr().out
    assert all(name in listed for name in oracles.ORACLES)
