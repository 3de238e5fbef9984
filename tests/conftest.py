import numpy as np
import pytest

import ibvt_ctrl as ib


@pytest.fixture(scope="session")
def p():
    return ib.paper_parameters()


@pytest.fixture
def rng():
    # Seeded: every run draws the same points.
    return np.random.default_rng(20261212)
