"""InputError says what is wrong and where."""

import pytest

from app.errors import InputError, Problem


def test_problem_names_file_row_column_and_field() -> None:
    problem = Problem("not a number", row=12, column="acc_x_m_s2", source="walk.csv")
    assert str(problem) == "walk.csv, row 12, column 'acc_x_m_s2': not a number"


def test_input_error_joins_all_problems() -> None:
    error = InputError(
        "must be positive", field="mass_kg", problems=[Problem("missing", field="sex")]
    )
    assert str(error) == "field 'mass_kg': must be positive; field 'sex': missing"
    assert error.to_dict()["problems"][1]["field"] == "sex"


def test_input_error_needs_a_problem() -> None:
    with pytest.raises(TypeError):
        InputError()
