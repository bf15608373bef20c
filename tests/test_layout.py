"""Kernel array layouts generated from field tables (ranger_est.layout)."""

import numba
import numpy as np
import pytest

from ranger_est.layout import layout

TABLE = (("A", 1, "first"), ("BLOCK", 3, "three slots"), ("C", 1, "last"))
L = layout("Example", TABLE)


def test_offsets_follow_the_table_and_size_is_the_total():
    assert (L.A, L.BLOCK, L.C, L.SIZE) == (0, 1, 4, 5)
    assert "``BLOCK`` (3 slots): three slots" in type(L).__doc__


@numba.njit
def _write(x):
    x[L.BLOCK + 2] = 7.0
    x[L.C] = 1.0


def test_compiled_code_indexes_with_the_layout():
    x = np.zeros(L.SIZE)
    _write(x)
    np.testing.assert_array_equal(x, [0, 0, 0, 7, 1])


@pytest.mark.parametrize("table", [(("A", 1, ""), ("A", 2, "")), (("SIZE", 1, ""),), (("A", 0, ""),)])
def test_bad_tables_are_refused(table):
    with pytest.raises(ValueError, match="layout Bad"):
        layout("Bad", table)


def test_the_legacy_kernel_layouts_keep_their_blocks_apart():
    from ranger_est.fusion import encoder_calibration as ec
    from ranger_est.fusion import legacy_variables as lk

    assert lk.N_PARAMS == lk.PARAMS.SCHED + ec.N_SCHEDULE
    assert lk.N_WORK == lk.WORK.CAL + ec.N_CAL_FLOAT
    assert lk.N_INT == lk.INTS.CAL + ec.N_CAL_INT
    assert lk.INTS.RAW - lk.INTS.OFFSETS == 3 and lk.INTS.INITIAL - lk.INTS.RAW == 3
