import math

import numpy as np
import pytest

from detectors.checks import OptionError, check, integer, number, one_of


class _Options:
    def __init__(self, **values):
        self.__dict__.update(values)


@pytest.mark.parametrize("domain,good,bad", [
    (integer(1), [1, 7, np.int64(3)], [0, 1.0, True, "2"]),
    (integer(3, odd=True), [3, 5], [4, 1]),
    (integer(0, 10), [0, 10], [-1, 11]),
    (number(0, ends="()"), [1e-9, 2, np.float32(0.5)], [0, -1, math.nan, False, "1"]),
    (number(0, 1, "(]"), [1.0, 0.5], [0.0, 1.5]),
    (number(-1, 1), [-1, 1], [-1.01]),
    (one_of(("ratio", "mutual")), ["ratio"], ["lightglue", 3]),
])
def test_domains_accept_their_values_only(domain, good, bad):
    assert all(domain.accepts(v) for v in good)
    assert not any(domain.accepts(v) for v in bad)


def test_expected_values_are_described():
    assert integer(1).expected == "an int >= 1"
    assert integer(3, odd=True).expected == "an odd int >= 3"
    assert integer(1, 10).expected == "an int in [1, 10]"
    assert number(0, ends="()").expected == "a number > 0"
    assert number(0, 1, "[)").expected == "a number in [0, 1)"
    assert number().expected == "a number"
    assert one_of(("a", "b")).expected == "one of a, b"


def test_check_names_the_first_bad_field():
    with pytest.raises(OptionError, match=r"^ratio 2.0 must be a number in \(0, 1\]$") as info:
        check(_Options(k=3, ratio=2.0, method="x"), k=integer(1), ratio=number(0, 1, "(]"), method=one_of(("y",)))
    assert isinstance(info.value, ValueError) and info.value.name == "ratio" and info.value.value == 2.0
    check(_Options(k=3), k=integer(1))  # a good value passes
