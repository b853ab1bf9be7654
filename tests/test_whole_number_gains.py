"""A gains file's whole numbers reach every law's ``int`` gains as ints (bench.control.whole_number_gains).

TOML numbers reach the law as floats (bench.scenarios.gains.load_gains), so a
count (a horizon, an iteration limit) written ``20`` arrived as ``20.0``; the
fix is general: every field annotated ``int`` of any law's gains dataclass gets
an int, and a non-whole float is a one-line error naming the gain.
"""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from bench.control import Controller, int_gain_fields, whole_number_gains
from bench.errors import InputError
from bench.scenarios.gains import gain_overrides, load_gains


@dataclass(frozen=True)
class CountingGains:
    """A law's gains with counts among its reals; no coercion of its own (its check demands a true int)."""

    k: float = 1.0  #: a real gain (1/s)
    window: int = 3  #: a count (samples)
    flag: bool = False  #: not a count
    maybe: int | None = None  #: not a plain int

    def __post_init__(self) -> None:
        if type(self.window) is not int or self.window < 1:
            raise ValueError(f"gain 'window': found {self.window!r}, expected a positive int")


class CountingLaw(Controller):
    name = "counting-test"
    Gains = CountingGains


def test_int_fields_are_the_fields_annotated_int():
    assert int_gain_fields(CountingGains) == ("window",)


def test_a_whole_float_becomes_an_int_and_nothing_else_changes():
    out = whole_number_gains(CountingGains, {"k": 2.0, "window": 7.0, "flag": True, "maybe": 4.0})
    assert out == {"k": 2.0, "window": 7, "flag": True, "maybe": 4.0}
    assert type(out["window"]) is int and type(out["k"]) is float and type(out["maybe"]) is float


@pytest.mark.parametrize("value", [7.5, float("inf"), float("nan")])
def test_a_float_that_is_not_whole_is_one_line_naming_the_gain(value):
    with pytest.raises(ValueError) as err:
        whole_number_gains(CountingGains, {"window": value})
    msg = str(err.value)
    assert "\n" not in msg and "'window'" in msg and repr(value) in msg and "a whole number" in msg


def test_the_law_gets_an_int_from_keyword_overrides_and_from_a_gains_object():
    assert type(CountingLaw(window=5.0).gains.window) is int  # the dataclass alone would refuse 5.0
    with pytest.raises(ValueError, match="positive int"):
        CountingGains(window=5.0)
    law = CountingLaw(gains=CountingGains(), k=3.0)
    assert law.gains == CountingGains(k=3.0) and type(law.gains.window) is int


def test_a_gains_file_hands_on_whole_numbers_as_ints(tmp_path):
    path = tmp_path / "g.toml"
    path.write_text('controller = "counting-test"\n[gains]\nk = 2\nwindow = 4\n')
    name, values = load_gains(path)
    assert name == "counting-test" and type(values["window"]) is float  # TOML numbers arrive as floats
    checked = gain_overrides(CountingLaw, values, f"gains file {path}")
    assert checked == {"k": 2.0, "window": 4} and type(checked["window"]) is int
    assert type(CountingLaw(**checked).gains.window) is int


def test_a_gains_file_with_a_fraction_for_a_count_is_an_input_error(tmp_path):
    path = tmp_path / "g.toml"
    path.write_text('controller = "counting-test"\n[gains]\nwindow = 4.5\n')
    _, values = load_gains(path)
    with pytest.raises(InputError) as err:
        gain_overrides(CountingLaw, values, f"gains file {path}")
    msg = str(err.value)
    assert "\n" not in msg and str(path) in msg and "gain 'window': found 4.5, expected a whole number" in msg


def test_nmpc_counts_from_a_file_are_ints_without_a_coercion_of_its_own(tmp_path):
    from bench.controllers.nmpc import NMPCController, NMPCGains

    path = tmp_path / "nmpc.toml"
    path.write_text('controller = "nmpc"\n[gains]\nhorizon = 12\nmax_iter = 1\n')
    _, values = load_gains(path)
    checked = gain_overrides(NMPCController, values, "file")
    assert type(checked["horizon"]) is int and type(checked["max_iter"]) is int
    g = NMPCGains(**checked)
    assert (g.horizon, g.max_iter) == (12, 1) and type(g.horizon) is int
    with pytest.raises(ValueError, match="expected a positive whole number"):  # its range checks stay
        NMPCGains(horizon=0)
