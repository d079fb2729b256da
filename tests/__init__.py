"""The test suite; it mirrors the package (tests/<package path>/test_<module>.py)."""

import pytest

# the shared helpers assert too: give them pytest's assertion messages, as test modules get
pytest.register_assert_rewrite("tests.helpers")
