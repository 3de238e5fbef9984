import numpy as np
import pytest
from hypothesis import settings

import ibvt_ctrl as ib


@pytest.fixture(scope="session")
def p():
    return ib.paper_parameters()


@pytest.fixture
def rng():
    # Seeded: every run draws the same points.
    return np.random.default_rng(20261212)


# Property tests draw the same examples on every run and machine (reproducible CI).
settings.register_profile("ci", derandomize=True, print_blob=True)
settings.load_profile("ci")
