"""Session-wide test settings."""

import pytest
from threadpoolctl import threadpool_limits


@pytest.fixture(autouse=True, scope="session")
def _one_blas_thread():
    # Multi-threaded BLAS spins on the GP's small matrices and slows the suite badly when the
    # other core is busy; episodes limit themselves, the rest of the tests follow suit.
    with threadpool_limits(limits=1, user_api="blas"):
        yield
