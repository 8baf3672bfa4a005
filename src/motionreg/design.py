"""Model formulas: design matrices from predictor tables, serialisable without pickle.

:class:`Design` wraps a formulaic model spec. The encoding seen in training
(categorical levels, center/scale statistics) is remembered, stored as plain
JSON and pinned again when the formula is re-parsed, so new rows get exactly
the same columns. A second evaluator, :meth:`Design.transform_rows`, builds the
same matrix without formulaic (microseconds for one row instead of
milliseconds); it is checked against formulaic on the training table when the
design is created.

Supported formula features
--------------------------
- numeric columns (bool columns count as 0/1), ``1`` / ``0`` / ``-1`` for the
  intercept;
- categoricals: string/categorical columns and ``C(x)`` (treatment contrasts,
  reference = first level; formulaic's full-rank rules decide where a level is
  dropped);
- interactions ``a:b`` and ``a*b`` (and everything formulaic expands into those,
  such as ``(a + b)**2``);
- ``I(expr)`` and numpy functions ``np.log(x)``, ``np.sqrt(x)``, ... with the
  arithmetic operators ``+ - * / ** %`` and numeric constants;
- ``center(expr)`` and ``scale(expr)`` at the top of a factor (training
  mean / standard deviation with ddof=1 remembered).

Anything else (splines ``bs()``, ``poly()``, custom contrasts, ``C(x, ...)``
options, lookups of Python objects) is rejected with a :class:`PredictorError`.
"""

from __future__ import annotations

import ast
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from .errors import PredictorError

__all__ = ["Design", "check_formula", "check_known_before", "formula_columns"]

FloatArray = NDArray[np.float64]

_SUPPORTED = (
    "supported: numeric columns, C(x) / string categoricals (treatment contrasts), "
    "interactions ':' and '*', I(...), np.<function>(...), center(...), scale(...)"
)
_SCALARS = (int, float, str, bool, np.number, np.bool_, np.str_)
_BINOPS = (ast.Add, ast.Sub, ast.Mult, ast.Div, ast.Pow, ast.Mod, ast.FloorDiv)
_UNARY = (ast.UAdd, ast.USub)


# ----------------------------------------------------------------- the grammar
#: Longest formula accepted (characters) and most syntax nodes in one.
MAX_FORMULA_LENGTH = 2000
_MAX_NODES = 600
#: Characters a formula may hold: letters, digits, "_", white space and the operators.
_FORMULA_CHARS = re.compile(r"[\w\s.+\-*/:()%,]*")
_IDENT = re.compile(r"[^\W\d_]\w*|[^\W\d]\w*")
#: numpy functions a formula may call (``np.log(x)``), all elementwise.
FORMULA_FUNCTIONS = frozenset({
    "abs", "absolute", "arccos", "arccosh", "arcsin", "arcsinh", "arctan", "arctan2",
    "arctanh", "cbrt", "ceil", "cos", "cosh", "deg2rad", "degrees", "exp", "exp2", "expm1",
    "fabs", "floor", "fmax", "fmin", "hypot", "log", "log10", "log1p", "log2", "maximum",
    "minimum", "negative", "positive", "power", "rad2deg", "radians", "reciprocal", "rint",
    "sign", "sin", "sinh", "sqrt", "square", "tan", "tanh", "trunc",
})
_WRAPPERS = ("C", "I", "center", "scale")
_GRAMMAR = ("a formula holds column names, numbers, + - * / ** : % and parentheses, and "
            "the calls C(x), I(...), center(...), scale(...), np.log(...) and other "
            "elementwise numpy functions (motionreg.design.FORMULA_FUNCTIONS)")


def check_formula(formula: object, *, what: str = "formula") -> str:
    """Check that ``formula`` follows the formula grammar, without evaluating anything.

    The grammar (a strict subset of formulaic's): column names (identifiers
    not starting with ``_``), finite numbers, the operators ``+ - * / ** : %``
    (``:`` is the interaction), parentheses, and the calls ``C(name)``,
    ``I(expr)``, ``center(expr)``, ``scale(expr)`` and ``np.<function>(args)``
    for the elementwise functions of :data:`FORMULA_FUNCTIONS`. No keyword
    arguments, attributes, subscripts, strings, braces, backticks or ``~``.
    The text is parsed by :func:`ast.parse` (``:`` read as ``&``) and every
    node is checked against that whitelist; nothing is compiled or run.

    Parameters
    ----------
    formula : object
        The candidate formula (a string).
    what : str, default "formula"
        How to name it in the error.

    Returns
    -------
    str
        ``formula``, unchanged.

    Raises
    ------
    PredictorError
        Anything outside the grammar, naming the offending part.

    Examples
    --------
    A formula is checked as text before formulaic sees it:

    >>> from motionreg.design import check_formula
    >>> check_formula("stature_m * C(phase) + np.log(weight_kg)")
    'stature_m * C(phase) + np.log(weight_kg)'
    >>> check_formula("__import__('os')")
    Traceback (most recent call last):
        ...
    motionreg.errors.PredictorError: formula "__import__('os')": character "'" is not allowed; ...
    """
    if not isinstance(formula, str):
        raise PredictorError(f"{what}: expected a string, got {type(formula).__name__}")
    if len(formula) > MAX_FORMULA_LENGTH:
        raise PredictorError(f"{what}: expected at most {MAX_FORMULA_LENGTH} characters, got "
                             f"{len(formula)}")
    if not _FORMULA_CHARS.fullmatch(formula):
        char = next(c for c in formula if not _FORMULA_CHARS.fullmatch(c))
        raise PredictorError(f"{what} {formula[:80]!r}: character {char!r} is not allowed; "
                             f"{_GRAMMAR}")
    if not formula.strip():
        raise PredictorError(f"{what}: empty formula")
    try:
        tree = ast.parse(formula.replace(":", "&").strip(), mode="eval")
    except (SyntaxError, ValueError, MemoryError, RecursionError):
        raise PredictorError(f"{what} {formula[:80]!r} is not a well-formed formula; "
                             f"{_GRAMMAR}") from None
    count = [0]

    def bad(node: ast.AST, why: str) -> PredictorError:
        return PredictorError(f"{what} {formula[:80]!r}: {why} ({ast.unparse(node)[:40]!r}) "
                              f"is not allowed; {_GRAMMAR}")

    def walk(node: ast.AST, depth: int) -> None:
        count[0] += 1
        if count[0] > _MAX_NODES or depth > 60:
            raise PredictorError(f"{what}: too long or too deeply nested")
        if isinstance(node, ast.BinOp):
            if not isinstance(node.op, (*_BINOPS, ast.BitAnd)):
                raise bad(node, f"operator {type(node.op).__name__}")
            walk(node.left, depth + 1)
            walk(node.right, depth + 1)
        elif isinstance(node, ast.UnaryOp):
            if not isinstance(node.op, _UNARY):
                raise bad(node, f"operator {type(node.op).__name__}")
            walk(node.operand, depth + 1)
        elif isinstance(node, ast.Name):
            if not _IDENT.fullmatch(node.id) or node.id.startswith("_"):
                raise bad(node, "name")
        elif isinstance(node, ast.Constant):
            v = node.value
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise bad(node, "constant")
        elif isinstance(node, ast.Call):
            if node.keywords or any(isinstance(a, ast.Starred) for a in node.args):
                raise bad(node, "keyword or starred argument")
            f = node.func
            if isinstance(f, ast.Name) and f.id in _WRAPPERS:
                if len(node.args) != 1:
                    raise bad(node, f"{f.id}() with {len(node.args)} arguments")
                if f.id == "C" and not isinstance(node.args[0], ast.Name):
                    raise bad(node, "C() of something else than a column name")
            elif not (isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name)
                      and f.value.id in ("np", "numpy") and f.attr in FORMULA_FUNCTIONS
                      and node.args):
                raise bad(node, "call")
            for a in node.args:
                walk(a, depth + 1)
        else:
            raise bad(node, type(node).__name__)

    walk(tree.body, 0)
    return formula


def formula_columns(formula: str) -> list[str]:
    """The table columns a formula reads, sorted (nothing is evaluated).

    Parameters
    ----------
    formula : str
        Right-hand side, e.g. ``"stature_m + C(sex) + np.log(age)"``.

    Returns
    -------
    list of str

    Raises
    ------
    PredictorError
        A formula outside the grammar (:func:`check_formula`).

    Examples
    --------
    >>> from motionreg.design import formula_columns
    >>> formula_columns("stature_m + C(sex) * target_z + np.log(age) + 1")
    ['age', 'sex', 'stature_m', 'target_z']
    """
    from formulaic import Formula

    check_formula(formula)
    try:
        parsed = Formula(formula)
    except Exception as exc:
        raise PredictorError(f"formula {formula!r} cannot be parsed: {exc}") from exc
    names: set[str] = set()
    for term in parsed:
        for factor in term.factors:
            if factor.expr not in ("1", "0"):
                names |= _factor_names(factor.expr)
    return sorted(names)


def check_known_before(formula: str, posthoc: Sequence[str], *, what: str = "formula") -> str:
    """Refuse a formula naming a column that is not known before the motion happens.

    A prediction input must be something a user knows before the motion
    (who moves, what the task is). Columns measured from the motion
    itself, such as its ``duration_s``, or bookkeeping of the recording
    session, such as UE-ADL's ``repetition``, would leak the answer into
    the prediction: a dataset declares them
    (:attr:`motionreg.MotionDataset.posthoc_columns`) and a model refuses a
    formula that names one.

    Parameters
    ----------
    formula : str
    posthoc : sequence of str
        The columns not known before the motion.
    what : str, default "formula"
        How to name the formula in the error.

    Returns
    -------
    str
        ``formula``, unchanged.

    Raises
    ------
    PredictorError
        The formula names a post-hoc column (the message names it).

    Examples
    --------
    >>> from motionreg.design import check_known_before
    >>> check_known_before("stature_m + target_z", ["duration_s", "repetition"])
    'stature_m + target_z'
    >>> check_known_before("stature_m + duration_s", ["duration_s", "repetition"])
    Traceback (most recent call last):
        ...
    motionreg.errors.PredictorError: formula 'stature_m + duration_s' names duration_s, ...
    """
    bad = [c for c in formula_columns(formula) if c in set(posthoc)]
    if bad:
        raise PredictorError(
            f"{what} {formula!r} names {', '.join(bad)}, which the dataset declares "
            f"post hoc (measured from the motion itself or unknown before it happens: "
            f"{sorted(set(posthoc))}); a prediction cannot use {'it' if len(bad) == 1 else 'them'}"
            ": remove it from the formula")
    return formula


def _jsonable(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    return v


# ----------------------------------------------------------------- factors
@dataclass(frozen=True)
class _Factor:
    """One factor of a term: its expression, kind and remembered state."""

    expr: str
    kind: str  # "numerical" or "categorical"
    levels: tuple[Any, ...] | None = None
    center: float | None = None
    scale: float | None = None


def _check_expr(node: ast.AST, expr: str, names: set[str], top: bool) -> None:
    """Validate a factor expression; collect the column names it reads."""
    if isinstance(node, ast.Expression):
        _check_expr(node.body, expr, names, top)
    elif isinstance(node, ast.Name):
        names.add(node.id)
    elif isinstance(node, ast.Constant) and isinstance(node.value, int | float) and not isinstance(
        node.value, bool
    ):
        return
    elif isinstance(node, ast.BinOp) and isinstance(node.op, _BINOPS):
        _check_expr(node.left, expr, names, False)
        _check_expr(node.right, expr, names, False)
    elif isinstance(node, ast.UnaryOp) and isinstance(node.op, _UNARY):
        _check_expr(node.operand, expr, names, False)
    elif isinstance(node, ast.Call):
        f = node.func
        if node.keywords:
            raise PredictorError(
                f"formula factor {expr!r}: keyword arguments are not supported; {_SUPPORTED}"
            )
        if (
            isinstance(f, ast.Attribute)
            and isinstance(f.value, ast.Name)
            and f.value.id in ("np", "numpy")
            and isinstance(getattr(np, f.attr, None), np.ufunc)
        ):
            for a in node.args:
                _check_expr(a, expr, names, False)
            return
        if isinstance(f, ast.Name) and f.id == "I" and len(node.args) == 1:
            _check_expr(node.args[0], expr, names, False)
            return
        if isinstance(f, ast.Name) and f.id in ("C", "center", "scale") and top:
            if len(node.args) != 1:
                raise PredictorError(
                    f"formula factor {expr!r}: {f.id}() takes exactly one argument here; "
                    f"{_SUPPORTED}"
                )
            inner = node.args[0]
            if f.id == "C" and not isinstance(inner, ast.Name):
                raise PredictorError(
                    f"formula factor {expr!r}: C() must wrap a column name; {_SUPPORTED}"
                )
            _check_expr(inner, expr, names, False)
            return
        name = ast.unparse(f)
        raise PredictorError(f"formula factor {expr!r}: function {name!r} is not supported; "
                             f"{_SUPPORTED}")
    else:
        raise PredictorError(
            f"formula factor {expr!r}: {type(node).__name__} is not supported; {_SUPPORTED}"
        )


def _factor_names(expr: str) -> set[str]:
    try:
        tree = ast.parse(expr, mode="eval")
    except SyntaxError as exc:
        raise PredictorError(f"formula factor {expr!r} is not a Python expression") from exc
    names: set[str] = set()
    _check_expr(tree, expr, names, True)
    return names


_NP_NAMESPACE: dict[str, Any] = {"np": np, "numpy": np, "I": lambda v: v, "__builtins__": {}}


@dataclass(frozen=True)
class _CompiledFactor:
    expr: str
    kind: str
    inner: str  # expression evaluated before center/scale or the categorical lookup
    op: str  # "", "center", "scale", "C"
    levels: tuple[Any, ...] | None
    center: float | None
    scale: float | None
    names: tuple[str, ...]  # columns read
    code: Any  # compiled inner expression (None for a plain column)
    lut: dict[Any, int] | None  # level -> code


def _compile(f: _Factor) -> _CompiledFactor:
    tree = ast.parse(f.expr, mode="eval").body
    op = ""
    inner = f.expr
    if isinstance(tree, ast.Call) and isinstance(tree.func, ast.Name) and tree.func.id in (
        "C",
        "center",
        "scale",
    ):
        op = tree.func.id
        inner = ast.unparse(tree.args[0])
    names = tuple(sorted(_factor_names(inner)))
    plain = isinstance(ast.parse(inner, mode="eval").body, ast.Name)
    code = None if plain else compile(inner, "<formula factor>", "eval")
    lut = None if f.levels is None else {lv: i for i, lv in enumerate(f.levels)}
    return _CompiledFactor(
        f.expr, f.kind, inner, op, f.levels, f.center, f.scale, names, code, lut
    )


# ------------------------------------------------------------------ design
class Design:
    """A design matrix builder from a model formula, fitted on a predictor table.

    Create it with :meth:`from_formula`; do not call the constructor directly.

    Attributes
    ----------
    formula : str
        The formula as given (re-parsed by formulaic with the encoding pinned).
    column_names : list of str
        Names of the design matrix columns, length p.
    variables : list of str
        Input columns the design reads from a table, sorted.

    Examples
    --------
    The encoding learnt from the training table (here the levels of ``phase``) is kept,
    so a new row gets the same columns; the fast path agrees with formulaic, and the
    design survives a JSON round trip:

    >>> import json
    >>> import pandas as pd
    >>> from motionreg.design import Design
    >>> table = pd.DataFrame({"stature_m": [1.6, 1.7, 1.8, 1.75],
    ...                       "phase": ["lift", "lower", "lift", "lower"]})
    >>> design = Design.from_formula("stature_m + C(phase)", table)
    >>> design.column_names
    ['Intercept', 'stature_m', 'C(phase)[T.lower]']
    >>> design.transform(pd.DataFrame({"stature_m": [1.65], "phase": ["lower"]})).tolist()
    [[1.0, 1.65, 1.0]]
    >>> design.transform_rows({"stature_m": 1.65, "phase": "lower"}).tolist()
    [[1.0, 1.65, 1.0]]
    >>> again = Design.from_dict(json.loads(json.dumps(design.to_dict())))
    >>> again.transform_rows({"stature_m": 1.9, "phase": "lift"}).tolist()
    [[1.0, 1.9, 0.0]]
    >>> design.transform_rows({"stature_m": 1.65, "phase": "carry"})
    Traceback (most recent call last):
        ...
    motionreg.errors.PredictorError: column 'phase' (factor 'C(phase)') has unknown level(s)
    ['carry'];
    known levels: ['lift', 'lower']
    """

    def __init__(
        self,
        formula: str,
        factors: Mapping[str, _Factor],
        terms: Sequence[Sequence[tuple[tuple[tuple[str, bool], ...], float]]],
        column_names: Sequence[str],
        variables: Sequence[str],
    ) -> None:
        self.formula = formula
        self._factors = dict(factors)
        self._terms = [list(t) for t in terms]
        self.column_names = list(column_names)
        self.variables = sorted(variables)
        self._compiled = {k: _compile(f) for k, f in self._factors.items()}
        self._spec: Any = None

    # ------------------------------------------------------------ creation
    @classmethod
    def from_formula(cls, formula: str, table: pd.DataFrame) -> Design:
        """Parse ``formula`` with formulaic and learn its encoding from ``table``.

        Parameters
        ----------
        formula : str
            Right-hand side only, e.g. ``"stature + C(target) * height"``.
        table : pandas.DataFrame, shape (n, n_columns)
            Training predictors.

        Raises
        ------
        PredictorError
            A formula with a left-hand side or an unsupported feature, a column
            missing from the table, a missing (NaN) predictor value.
        """
        from formulaic import model_matrix

        if not isinstance(formula, str) or not formula.strip():
            raise PredictorError(f"Expected a formula string such as 'x + C(g)', got {formula!r}")
        if "~" in formula:
            raise PredictorError(
                f"formula {formula!r}: give the right-hand side only (no '~'); the responses "
                "are the motion curves"
            )
        check_formula(formula)
        if not isinstance(table, pd.DataFrame):
            raise PredictorError(f"Expected a pandas DataFrame, got {type(table).__name__}")
        if len(table) == 0:
            raise PredictorError("predictor table has no rows")
        # validate factor expressions before formulaic evaluates anything
        from formulaic import Formula

        try:
            parsed = Formula(formula)
        except Exception as exc:
            raise PredictorError(f"formula {formula!r} cannot be parsed: {exc}") from exc
        if type(parsed).__name__ != "SimpleFormula":
            raise PredictorError(f"formula {formula!r}: structured formulas are not supported")
        variables: set[str] = set()
        for term in parsed:
            for factor in term.factors:
                if factor.expr == "1":
                    continue
                variables |= _factor_names(factor.expr)
        missing = sorted(v for v in variables if v not in table.columns)
        if missing:
            raise PredictorError(
                f"formula {formula!r} needs column(s) {missing} that the table does not have "
                f"(columns: {list(map(str, table.columns))})"
            )
        try:
            mm = model_matrix(formula, table, na_action="raise", output="numpy")
        except Exception as exc:
            raise PredictorError(f"formula {formula!r} cannot be evaluated: {exc}") from exc
        spec = mm.model_spec
        factors: dict[str, _Factor] = {}
        for expr, (kind, state) in spec.encoder_state.items():
            kind_s = str(getattr(kind, "value", kind))
            if kind_s == "categorical":
                cats = tuple(_jsonable(c) for c in state["categories"])
                contrasts = state.get("contrasts")
                if contrasts is not None and type(contrasts.contrasts).__name__ not in (
                    "TreatmentContrasts",
                ):
                    raise PredictorError(f"formula factor {expr!r}: only treatment contrasts are "
                                         f"supported; {_SUPPORTED}")
                factors[expr] = _Factor(expr, "categorical", levels=cats)
            elif kind_s in ("numerical", "constant"):
                factors[expr] = _Factor(expr, kind_s)
            else:
                raise PredictorError(f"formula factor {expr!r} has kind {kind_s!r}; {_SUPPORTED}")
        for expr, state in spec.transform_state.items():
            if expr not in factors:
                raise PredictorError(
                    f"formula {formula!r}: stateful transform {expr!r} must be a whole factor "
                    f"(e.g. center(x), not I(center(x) ** 2)); {_SUPPORTED}"
                )
            sc = state.get("scale")
            factors[expr] = _Factor(
                expr,
                "numerical",
                center=float(state["center"]) if state.get("center") is not None else None,
                scale=float(sc) if sc is not None else None,
            )
        terms: list[list[tuple[tuple[tuple[str, bool], ...], float]]] = []
        names: list[str] = []
        for st in spec.structure:
            scoped_list: list[tuple[tuple[tuple[str, bool], ...], float]] = []
            for scoped in st.scoped_terms:
                fs = tuple((sf.factor.expr, bool(sf.reduced)) for sf in scoped.factors)
                for fe, _ in fs:
                    if fe not in factors:
                        raise PredictorError(f"formula factor {fe!r} has no recorded encoding")
                scoped_list.append((fs, float(scoped.scale if scoped.scale is not None else 1)))
            terms.append(scoped_list)
            names.extend(st.columns)
        design = cls(formula, factors, terms, names, sorted(variables))
        design._spec = spec
        # the fast path must agree with formulaic on the training data
        x_ref = np.asarray(mm, dtype=np.float64)
        try:
            x_fast = design.transform_rows(
                {v: table[v].to_numpy() for v in design.variables}, n_rows=len(table)
            )
        except PredictorError:
            raise
        except Exception as exc:
            raise PredictorError(f"formula {formula!r} is not supported ({exc}); {_SUPPORTED}")\
                from exc
        if x_fast.shape != x_ref.shape or not np.allclose(
            x_fast, x_ref, rtol=1e-12, atol=1e-12, equal_nan=True
        ):
            raise PredictorError(
                f"formula {formula!r} uses a feature the fast evaluator does not reproduce; "
                f"{_SUPPORTED}"
            )
        return design

    # ------------------------------------------------------------ properties
    @property
    def n_columns(self) -> int:
        """Number of design columns p."""
        return len(self.column_names)

    @property
    def numeric_variables(self) -> list[str]:
        """Input columns read as numbers: the variables of the non-categorical terms.

        Examples
        --------
        >>> import pandas as pd
        >>> t = pd.DataFrame({"stature_m": [1.6, 1.8], "sex": ["f", "m"]})
        >>> Design.from_formula("stature_m + C(sex)", t).numeric_variables
        ['stature_m']
        """
        out: list[str] = []
        for cf in self._compiled.values():
            if cf.levels is None:
                out += [n for n in cf.names if n not in out]
        return out

    @property
    def categorical_levels(self) -> dict[str, list[Any]]:
        """Known levels of each categorical factor."""
        return {
            k: list(f.levels) for k, f in self._factors.items() if f.levels is not None
        }

    def __repr__(self) -> str:
        return f"Design({self.formula!r}, p={self.n_columns})"

    # ------------------------------------------------------------ validation
    def _check_levels(self, cols: Mapping[str, Any]) -> None:
        for cf in self._compiled.values():
            if cf.levels is None:
                continue
            vals = np.atleast_1d(np.asarray(cols[cf.inner]))
            lut = cf.lut or {}
            try:
                bad = [v for v in set(vals.tolist()) if v not in lut]
            except TypeError:
                bad = [v for v in vals.tolist() if v not in lut]
            if bad:
                raise PredictorError(
                    f"column {cf.inner!r} (factor {cf.expr!r}) has unknown level(s) "
                    f"{[_jsonable(b) for b in bad][:5]}; known levels: {list(cf.levels)}"
                )

    def _check_columns(self, available: Sequence[str] | set[str]) -> None:
        missing = [v for v in self.variables if v not in available]
        if missing:
            raise PredictorError(
                f"predictor column(s) {missing} are missing (the formula {self.formula!r} "
                f"needs {self.variables}; got {sorted(map(str, available))})"
            )

    # ------------------------------------------------------------ formulaic
    def _formulaic_spec(self) -> Any:
        if self._spec is None:
            from formulaic import ModelSpec
            from formulaic.parser.types.factor import Factor as _F

            encoder_state: dict[str, Any] = {}
            transform_state: dict[str, Any] = {}
            for expr, f in self._factors.items():
                if f.kind == "categorical":
                    encoder_state[expr] = ("categorical", {"categories": list(f.levels or ())})
                else:
                    encoder_state[expr] = (f.kind, {})
                cf = self._compiled[expr]
                if cf.op in ("center", "scale"):
                    transform_state[expr] = {"ddof": 1, "center": f.center, "scale": f.scale}
            encoder_state = {k: (_F.Kind(v[0]), v[1]) for k, v in encoder_state.items()}
            self._spec = ModelSpec(
                formula=self.formula,
                materializer="pandas",
                ensure_full_rank=True,
                na_action="raise",
                output="numpy",
                encoder_state=encoder_state,
                transform_state=transform_state,
            )
        return self._spec

    def transform(self, table: pd.DataFrame) -> FloatArray:
        """Design matrix of new rows through formulaic (the reference path).

        Parameters
        ----------
        table : pandas.DataFrame, shape (n, n_columns)

        Returns
        -------
        ndarray, shape (n, p)

        Raises
        ------
        PredictorError
            A missing column, an unknown categorical level or a missing value.
        """
        if not isinstance(table, pd.DataFrame):
            raise PredictorError(f"Expected a pandas DataFrame, got {type(table).__name__}")
        self._check_columns(set(map(str, table.columns)))
        self._check_levels({v: table[v].to_numpy() for v in self.variables})
        try:
            mm = self._formulaic_spec().get_model_matrix(table)
        except Exception as exc:
            raise PredictorError(f"cannot build the design matrix of {self.formula!r}: {exc}")\
                from exc
        x = np.asarray(mm, dtype=np.float64)
        if x.shape != (len(table), self.n_columns):
            raise PredictorError(
                f"formulaic built a design of shape {x.shape}, expected "
                f"({len(table)}, {self.n_columns})"
            )
        return x

    # ------------------------------------------------------------ fast path
    def transform_rows(
        self, rows: Mapping[str, ArrayLike], *, n_rows: int | None = None
    ) -> FloatArray:
        """Design matrix without formulaic (fast path), equal to :meth:`transform`.

        Parameters
        ----------
        rows : mapping of str to scalar or array_like, shape (n,)
            One entry per needed column (see :attr:`variables`); scalars count
            as one row and broadcast against arrays.
        n_rows : int, optional
            Number of rows when no column gives it (a formula that reads no
            column, such as ``"1"``); default 1.

        Returns
        -------
        ndarray, shape (n, p)
        """
        try:  # one row of plain scalars: skip the array machinery
            vals = {v: rows[v] for v in self.variables}
            one = n_rows is None or n_rows == 1
            if one and all(isinstance(a, _SCALARS) for a in vals.values()):
                return self._transform_one(vals)
        except (KeyError, TypeError, PredictorError):
            pass  # the general path below reports the problem precisely
        if not isinstance(rows, Mapping):
            raise PredictorError(
                f"Expected a mapping of column -> values, got {type(rows).__name__}"
            )
        self._check_columns(set(rows))
        raw = {v: np.atleast_1d(np.asarray(rows[v])) for v in self.variables}
        n = 1 if n_rows is None else int(n_rows)
        for v, a in raw.items():
            if a.ndim != 1:
                raise PredictorError(f"column {v!r}: expected a scalar or 1-D array, got shape "
                                     f"{a.shape}")
            if a.shape[0] != 1:
                if n != 1 and a.shape[0] != n:
                    raise PredictorError(f"column {v!r} has {a.shape[0]} rows, other columns "
                                         f"have {n}")
                n = a.shape[0]
        self._check_levels(raw)
        if n == 1:
            return self._transform_one({k: v[0] for k, v in raw.items()})
        plan = self._main_effects_plan()
        if plan is not None:
            return self._transform_main_effects(plan, raw, n)
        numeric: dict[str, FloatArray] = {}

        def num(name: str) -> FloatArray:
            if name not in numeric:
                a = raw[name]
                if a.dtype.kind not in "biuf":
                    raise PredictorError(
                        f"column {name!r} is used as a number but holds {a.dtype} values"
                    )
                numeric[name] = np.broadcast_to(a.astype(np.float64), (n,))
            return numeric[name]

        enc: dict[tuple[str, bool], FloatArray] = {}

        def encode(expr: str, reduced: bool) -> FloatArray:
            key = (expr, reduced)
            if key in enc:
                return enc[key]
            cf = self._compiled[expr]
            if cf.levels is not None:
                lut = cf.lut or {}
                vals = raw[cf.inner]
                if vals.shape[0] == 1:
                    out = np.zeros((1, len(cf.levels)), dtype=np.float64)
                    out[0, lut[vals[0].item() if isinstance(vals[0], np.generic) else vals[0]]] = 1
                    if n != 1:
                        out = np.repeat(out, n, axis=0)
                else:
                    codes = np.fromiter((lut[v] for v in vals.tolist()), dtype=np.intp, count=n)
                    out = np.zeros((n, len(cf.levels)), dtype=np.float64)
                    out[np.arange(n), codes] = 1.0
                if reduced:
                    out = out[:, 1:]
            else:
                if cf.code is None:
                    val = num(cf.inner)
                else:
                    ns = dict(_NP_NAMESPACE)
                    for nm in cf.names:
                        ns[nm] = num(nm)
                    val = np.broadcast_to(
                        np.asarray(eval(cf.code, ns), dtype=np.float64), (n,)
                    )
                if not np.all(np.isfinite(val)):
                    i = int(np.flatnonzero(~np.isfinite(val))[0])
                    raise PredictorError(f"factor {expr!r} is not finite in row {i}")
                if cf.center is not None:
                    val = val - cf.center
                if cf.scale is not None:
                    val = val / cf.scale
                out = val[:, None]
            enc[key] = out
            return out

        blocks: list[FloatArray] = []
        for term in self._terms:
            for factors, scale in term:
                block = np.ones((n, 1), dtype=np.float64)
                for expr, reduced in factors:
                    f = encode(expr, reduced)
                    block = (f[:, :, None] * block[:, None, :]).reshape(n, -1)
                if scale != 1.0:
                    block = block * scale
                blocks.append(block)
        if not blocks:
            return np.zeros((n, 0), dtype=np.float64)
        x = np.concatenate(blocks, axis=1)
        if x.shape[1] != self.n_columns:
            raise PredictorError(
                f"fast design has {x.shape[1]} columns, expected {self.n_columns}"
            )
        return x

    def _main_effects_plan(self) -> list[tuple[str | None, float]] | None:
        """``(column or None for the intercept, scale)`` per design column, when every term
        is the intercept or one plain numeric column (no levels, expression or centring);
        else None. Cached."""
        cached = self.__dict__.get("_plan_cache", False)
        if cached is not False:
            return cached  # type: ignore[no-any-return]
        plan: list[tuple[str | None, float]] | None = []
        for term in self._terms:
            for factors, scale in term:
                if not factors:
                    plan.append((None, float(scale)))  # type: ignore[union-attr]
                    continue
                cf = self._compiled[factors[0][0]] if len(factors) == 1 else None
                if (cf is None or cf.levels is not None or cf.code is not None
                        or cf.center is not None or cf.scale is not None):
                    plan = None
                    break
                plan.append((cf.inner, float(scale)))  # type: ignore[union-attr]
            if plan is None:
                break
        if plan is not None and len(plan) != self.n_columns:
            plan = None
        self.__dict__["_plan_cache"] = plan
        return plan

    def _transform_main_effects(self, plan: list[tuple[str | None, float]],
                                raw: Mapping[str, NDArray[Any]], n: int) -> FloatArray:
        """The design of a main-effects formula by column copies (same values as the
        general path: each column times its scale)."""
        x = np.empty((n, len(plan)), dtype=np.float64)
        for j, (name, scale) in enumerate(plan):
            if name is None:
                x[:, j] = scale
                continue
            a = raw[name]
            if a.dtype.kind not in "biuf":
                raise PredictorError(
                    f"column {name!r} is used as a number but holds {a.dtype} values"
                )
            x[:, j] = a
            if scale != 1.0:
                x[:, j] *= scale
            if not np.all(np.isfinite(x[:, j])):
                i = int(np.flatnonzero(~np.isfinite(x[:, j]))[0])
                raise PredictorError(f"factor {name!r} is not finite in row {i}")
        return x

    def _transform_one(self, vals: Mapping[str, Any]) -> FloatArray:
        """One row with plain Python scalars (much faster than numpy for n = 1).

        Raises KeyError-free PredictorError on an unknown level or a non-number.
        """
        enc: dict[tuple[str, bool], list[float]] = {}
        row: list[float] = []
        for term in self._terms:
            for factors, scale in term:
                block = [scale]
                for expr, reduced in factors:
                    key = (expr, reduced)
                    f = enc.get(key)
                    if f is None:
                        cf = self._compiled[expr]
                        if cf.lut is not None:
                            code = cf.lut.get(vals[cf.inner])
                            if code is None:
                                raise PredictorError(
                                    f"column {cf.inner!r} (factor {cf.expr!r}) has unknown "
                                    f"level(s) {[_jsonable(vals[cf.inner])]}; known levels: "
                                    f"{list(cf.levels or ())}"
                                )
                            f = [0.0] * len(cf.lut)
                            f[code] = 1.0
                            if reduced:
                                f = f[1:]
                        else:
                            if cf.code is None:
                                v = vals[cf.inner]
                            else:
                                ns = dict(_NP_NAMESPACE)
                                for nm in cf.names:
                                    ns[nm] = vals[nm]
                                v = eval(cf.code, ns)
                            if isinstance(v, str) or not isinstance(
                                v, int | float | np.number | np.bool_
                            ):
                                raise PredictorError(
                                    f"factor {expr!r} is used as a number but got {v!r}"
                                )
                            fv = float(v)
                            if not math.isfinite(fv):
                                raise PredictorError(f"factor {expr!r} is not finite in row 0")
                            if cf.center is not None:
                                fv -= cf.center
                            if cf.scale is not None:
                                fv /= cf.scale
                            f = [fv]
                        enc[key] = f
                    block = [a * b for a in f for b in block]
                row.extend(block)
        x = np.array([row], dtype=np.float64)
        if x.shape[1] != self.n_columns:
            raise PredictorError(
                f"fast design has {x.shape[1]} columns, expected {self.n_columns}"
            )
        return x

    # ------------------------------------------------------------ serialise
    def to_dict(self) -> dict[str, Any]:
        """JSON-able state; :meth:`from_dict` rebuilds an identical design."""
        return {
            "type": "Design",
            "version": 1,
            "formula": self.formula,
            "column_names": list(self.column_names),
            "variables": list(self.variables),
            "factors": [
                {
                    "expr": f.expr,
                    "kind": f.kind,
                    "levels": None if f.levels is None else [_jsonable(v) for v in f.levels],
                    "center": f.center,
                    "scale": f.scale,
                }
                for f in self._factors.values()
            ],
            "terms": [
                [
                    {"factors": [[e, r] for e, r in factors], "scale": scale}
                    for factors, scale in term
                ]
                for term in self._terms
            ],
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Design:
        """Rebuild a design from :meth:`to_dict` output (no data needed)."""
        if d.get("type") != "Design":
            raise PredictorError(f"Expected a dict with type 'Design', got {d.get('type')!r}")
        try:
            factors = {}
            for fd in d["factors"]:
                lv = fd.get("levels")
                c = fd.get("center")
                s = fd.get("scale")
                factors[str(fd["expr"])] = _Factor(
                    str(fd["expr"]),
                    str(fd["kind"]),
                    levels=None if lv is None else tuple(lv),
                    center=None if c is None else float(c),
                    scale=None if s is None else float(s),
                )
            terms = [
                [
                    (tuple((str(e), bool(r)) for e, r in sc["factors"]), float(sc["scale"]))
                    for sc in term
                ]
                for term in d["terms"]
            ]
            check_formula(d["formula"], what="design formula")
            for fe, f in factors.items():
                check_formula(fe, what="design factor")
                _factor_names(fe)
                if f.kind not in ("numerical", "categorical", "constant"):
                    raise PredictorError(f"factor {fe!r} has unknown kind {f.kind!r}")
            for term in terms:
                for fs, _ in term:
                    for fe, _r in fs:
                        if fe not in factors:
                            raise PredictorError(f"term uses unknown factor {fe!r}")
            return cls(
                str(d["formula"]), factors, terms, list(d["column_names"]), list(d["variables"])
            )
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, PredictorError):
                raise
            raise PredictorError(f"invalid Design dict: {exc!r}") from exc

