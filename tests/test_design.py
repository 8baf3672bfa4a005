"""Design: formulaic formulas, remembered encoding, JSON round trip, fast path."""

from __future__ import annotations

import json
import re

import numpy as np
import pandas as pd
import pytest
from formulaic import model_matrix
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from motionreg.design import Design
from motionreg.errors import PredictorError


def _table(seed: int, n: int = 40) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    return pd.DataFrame(
        {
            "x": rng.normal(size=n),
            "z": rng.uniform(0.5, 2.0, n),
            "g": rng.choice(["a", "b", "c"], n),
            "h": rng.choice(["u", "v"], n),
            "k": rng.integers(0, 3, n),
            "flag": rng.random(n) > 0.5,
        }
    )


FORMULAS = [
    "1",
    "x",
    "x + z",
    "0 + x + z + flag",
    "0 + C(g)",
    "x * C(g)",
    "C(g):C(h)",
    "x:z + x:C(g):C(h)",
    "(x + z + g)**2",
    "0 + C(g) + x:C(h)",
    "C(k) * x + flag",
    "np.log(z) + I(x ** 2) + I(x * z - 1)",
    "center(z) + scale(x) + g:h",
    "x * C(g) + center(np.log(z)) + scale(x) + I(x**2) + g:h + flag",
]


def _rows(df: pd.DataFrame, design: Design) -> dict[str, np.ndarray]:
    return {v: df[v].to_numpy() for v in design.variables}


@pytest.mark.parametrize("formula", FORMULAS)
def test_matches_formulaic_and_round_trips(formula: str) -> None:
    train, new = _table(0), _table(1, n=17)
    d = Design.from_formula(formula, train)
    ref = model_matrix(formula, train, na_action="raise")
    assert d.column_names == list(ref.columns)
    np.testing.assert_allclose(d.transform(train), np.asarray(ref, dtype=float), atol=0)
    # new rows: formulaic with pinned state == formulaic spec of the training fit
    x_new = d.transform(new)
    np.testing.assert_allclose(x_new, np.asarray(ref.model_spec.get_model_matrix(new), float))
    # fast path, batch and one row at a time
    np.testing.assert_allclose(d.transform_rows(_rows(new, d), n_rows=len(new)), x_new,
                               rtol=1e-13, atol=1e-13)
    one = np.vstack([d.transform_rows({v: new[v].iloc[i] for v in d.variables})
                     for i in range(len(new))])
    np.testing.assert_allclose(one, x_new, rtol=1e-13, atol=1e-13)
    # JSON round trip without pickle; both paths identical after reload
    d2 = Design.from_dict(json.loads(json.dumps(d.to_dict())))
    assert d2.column_names == d.column_names and d2.variables == d.variables
    np.testing.assert_array_equal(d2.transform(new), x_new)
    np.testing.assert_allclose(d2.transform_rows(_rows(new, d), n_rows=len(new)), x_new,
                               rtol=1e-13, atol=1e-13)


def test_stateful_transforms_use_training_statistics() -> None:
    train = _table(0)
    d = Design.from_formula("center(z) + scale(x)", train)
    new = pd.DataFrame({"z": [train.z.mean()], "x": [train.x.mean() + train.x.std(ddof=1)]})
    np.testing.assert_allclose(d.transform(new), [[1.0, 0.0, 1.0]], atol=1e-12)
    np.testing.assert_allclose(d.transform_rows({"z": new.z[0], "x": new.x[0]}),
                               [[1.0, 0.0, 1.0]], atol=1e-12)


def test_categorical_levels_remembered_for_a_subset() -> None:
    train = _table(0)
    d = Design.from_formula("x + C(g)", train)
    one = pd.DataFrame({"x": [0.5], "g": ["c"]})  # a table with one level only
    np.testing.assert_array_equal(d.transform(one), [[1.0, 0.5, 0.0, 1.0]])
    assert d.categorical_levels == {"C(g)": ["a", "b", "c"]}


def test_unknown_level_names_level_and_known_levels() -> None:
    d = Design.from_formula("x * C(g)", _table(0))
    bad = pd.DataFrame({"x": [0.1], "g": ["zz"]})
    for call in (lambda: d.transform(bad), lambda: d.transform_rows({"x": 0.1, "g": "zz"})):
        with pytest.raises(PredictorError, match=r"'g'.*'zz'.*known levels: \['a', 'b', 'c'\]"):
            call()


def test_missing_column_is_named() -> None:
    d = Design.from_formula("x + C(h)", _table(0))
    with pytest.raises(PredictorError, match=r"\['h'\] are missing"):
        d.transform(pd.DataFrame({"x": [1.0]}))
    with pytest.raises(PredictorError, match=r"\['h'\] are missing"):
        d.transform_rows({"x": 1.0})
    with pytest.raises(PredictorError, match="'nope'"):
        Design.from_formula("x + nope", _table(0))


@pytest.mark.parametrize(
    "formula",
    ["bs(x)", "poly(x, 2)", "C(g, contr.sum)", "I(center(x) ** 2)", "y ~ x", "x + foo(z)",
     "x[0]"],
)
def test_unsupported_features_rejected(formula: str) -> None:
    with pytest.raises(PredictorError):
        Design.from_formula(formula, _table(0))


def test_missing_value_in_predictors_is_an_error() -> None:
    df = _table(0)
    df.loc[3, "x"] = np.nan
    with pytest.raises(PredictorError):
        Design.from_formula("x + z", df)


_TERMS = ["x", "z", "C(g)", "h", "C(k)", "flag", "np.log(z)", "I(x**2)", "center(z)",
          "scale(x)", "x:C(g)", "C(g):h", "x:z", "z:C(h)"]


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    terms=st.lists(st.sampled_from(_TERMS), min_size=1, max_size=5, unique=True),
    intercept=st.booleans(),
    seed=st.integers(0, 10_000),
    n_new=st.integers(1, 9),
)
def test_fast_path_equals_formulaic_property(
    terms: list[str], intercept: bool, seed: int, n_new: int
) -> None:
    formula = ("" if intercept else "0 + ") + " + ".join(terms)
    train, new = _table(seed, n=30), _table(seed + 1, n=n_new)
    d = Design.from_formula(formula, train)
    x_ref = d.transform(new)
    np.testing.assert_allclose(d.transform_rows(_rows(new, d), n_rows=len(new)), x_ref,
                               rtol=1e-12, atol=1e-12)
    d2 = Design.from_dict(json.loads(json.dumps(d.to_dict())))
    np.testing.assert_array_equal(d2.transform(new), x_ref)


def test_intercept_only_formula_gives_one_row_per_table_row() -> None:
    d = Design.from_formula("1", _table(0))
    assert d.variables == [] and d.column_names == ["Intercept"]
    np.testing.assert_array_equal(d.transform(_table(1, n=5)), np.ones((5, 1)))
    np.testing.assert_array_equal(d.transform_rows({}, n_rows=5), np.ones((5, 1)))


@pytest.mark.parametrize("formula", ["x + z", "x + I(z * 2)"])
def test_non_finite_rows_name_the_factor_and_row(formula: str) -> None:
    """Both fast paths (main effects by column copy, general) refuse NaN and say where."""
    d = Design.from_formula(formula, _table(0))
    rows = {"x": np.array([0.1, np.nan, 0.3]), "z": np.array([1.0, 2.0, 3.0])}
    with pytest.raises(PredictorError, match=r"'x' is not finite in row 1"):
        d.transform_rows(rows, n_rows=3)


@pytest.mark.parametrize(("formula", "why"), [
    (3, "expected a string"),
    ("a + " * 600 + "a", "at most 2000 characters"),
    ("a ~ b", "character '~'"),
    ("a = 1", "character '='"),
    ("   ", "empty formula"),
    ("a + (b", "not a well-formed formula"),
    ("not a", "operator Not"),
    ("_hidden + a", "name"),
    ("a + 1e999", "constant"),
    ("np.log(*a)", "keyword or starred"),
    ("C(1)", "C() of something else"),
    ("C(a, b)", "C() with 2 arguments"),
    ("os.system(a)", "call"),
    ("np.load(a)", "call"),
    ("np.log()", "call"),
    ("a.b + c", "Attribute"),
    ("a, b", "Tuple"),
    ("a if b else c", "IfExp"),
    ("-" * 80 + "a", "too long or too deeply nested"),
    ("+".join(["a"] * 650), "too long or too deeply nested"),
])
def test_formula_grammar_refuses(formula: object, why: str) -> None:
    """The grammar checked before formulaic sees a formula (formulaic evaluates Python)."""
    from motionreg.design import check_formula

    with pytest.raises(PredictorError, match=re.escape(why)):
        check_formula(formula)


@pytest.mark.parametrize("formula", [
    "stature_m", "stature_m + C(sex) + age:stature_m", "np.log(stature_m) ** 2 - 1.5",
    "I(stature_m / 2) + center(age) + scale(age)", "np.arctan2(a, b) % 3",
])
def test_formula_grammar_accepts(formula: str) -> None:
    from motionreg.design import check_formula

    assert check_formula(formula) == formula


# ------------------------------------------------------------------ post-hoc columns
def test_formula_columns_lists_what_a_formula_reads() -> None:
    from motionreg.design import formula_columns

    assert formula_columns("stature_m + C(sex) * target_z + np.log(age) + 1") == [
        "age", "sex", "stature_m", "target_z"]
    assert formula_columns("1") == []
    with pytest.raises(PredictorError):
        formula_columns("__import__('os')")


def test_check_known_before_refuses_post_hoc_columns() -> None:
    from motionreg.design import check_known_before

    posthoc = ["duration_s", "repetition"]
    assert check_known_before("stature_m + target_z", posthoc) == "stature_m + target_z"
    for f in ("stature_m + duration_s", "np.log(duration_s)", "C(repetition)",
              "stature_m:repetition", "I(duration_s ** 2)"):
        with pytest.raises(PredictorError, match="post hoc"):
            check_known_before(f, posthoc)
    with pytest.raises(PredictorError, match="length_formula 'duration_s'"):
        check_known_before("duration_s", posthoc, what="length_formula")
