"""The controller's plant model in C: M(q) and C(q, q') of eq 8 for a law that reads them (the SOSMC).

The equations are not written again: ``mass_and_bias_terms`` of the sympy-generated
model/_dynamics_generated.py is translated from its syntax tree, every operation in the order
Python (and numba, which compiles it as it is) evaluates it: expressions fully parenthesised,
``a ** 2`` as ``(a * a)`` (numba's unrolled power), integer literals as floating-point ones. The
loop closure and the sines and cosines it takes (model/dynamics_compiled.py: ``closure``, ``trig``)
are restated below operation for operation; tests/test_export.py checks the whole against the
compiled plant to the last bit.
"""
from __future__ import annotations

import ast
import inspect

from spatialpend_cli.control.export.cform import CWriter
from spatialpend_cli.model import _dynamics_generated as generated

FUNCTION = "mass_and_bias_terms"
_OPERATORS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}


class _Translator:
    """Expressions of the generated code (names, numbers, + - * /, unary -, ** by a whole number) in C."""

    def __init__(self, c: CWriter):
        self.c = c
        self.bound: dict[str, str] = {}       # a Python name -> the C variable holding its current value
        self.used: set[str] = set()           # C variables read
        self.rebound: dict[str, int] = {}     # how often each name was bound before

    def bind(self, name: str) -> str:
        """A C variable for a new value of `name` (Python rebinds names: the generated code's c2 is cos(theta2),
        then a bias term)."""
        self.rebound[name] = self.rebound.get(name, -1) + 1
        variable = f"{name}_v{self.rebound[name]}" if self.rebound[name] else name
        self.bound[name] = variable
        return variable

    def expression(self, node: ast.expr) -> str:
        if isinstance(node, ast.Name):
            variable = self.bound[node.id]
            self.used.add(variable)
            return variable
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
            return self.c.lit(node.value)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            return f"(-{self.expression(node.operand)})"
        if isinstance(node, ast.BinOp) and type(node.op) in _OPERATORS:
            return f"({self.expression(node.left)} {_OPERATORS[type(node.op)]} {self.expression(node.right)})"
        if (isinstance(node, ast.BinOp) and isinstance(node.op, ast.Pow) and isinstance(node.right, ast.Constant)
                and isinstance(node.right.value, int) and node.right.value >= 1):
            return self.power(self.expression(node.left), node.right.value)
        raise ValueError(f"{FUNCTION}: no C for {ast.unparse(node)!r}")

    @staticmethod
    def power(base: str, exponent: int) -> str:
        """base ** exponent as numba unrolls it (numbers.static_power_impl): square-and-multiply from
        the lowest bit, the leading 1 * dropped (exact)."""
        result, square = None, base
        while exponent:
            if exponent & 1:
                result = square if result is None else f"({result} * {square})"
            exponent >>= 1
            if exponent:
                square = f"({square} * {square})"
        return result


def _function_tree() -> ast.FunctionDef:
    tree = ast.parse(inspect.getsource(getattr(generated, FUNCTION)))
    return tree.body[0]


def plant_terms(c: CWriter) -> str:
    """``static void plant_terms(trig[10], rates[4], out[14])``: M's upper triangle then C (generated order),
    the plant's 16 parameters read from the constant ``model`` (generated.PARAM_NAMES order)."""
    function = _function_tree()
    inputs = {arg.arg: index for index, arg in enumerate(function.args.args)}   # trig, rates, params
    sources = {0: "trig", 1: "rates", 2: "model"}
    translator = _Translator(c)
    unpacked, lines, outputs = [], [], None
    for statement in function.body:
        if isinstance(statement, ast.Expr) and isinstance(statement.value, ast.Constant):
            continue                                    # the docstring
        if isinstance(statement, ast.Assign) and isinstance(statement.targets[0], ast.Tuple):
            source = sources[inputs[statement.value.id]]
            unpacked += [(translator.bind(element.id), f"{source}[{i}]")
                         for i, element in enumerate(statement.targets[0].elts)]
        elif isinstance(statement, ast.Assign):
            value = translator.expression(statement.value)
            lines.append((translator.bind(statement.targets[0].id), value))
        elif isinstance(statement, ast.Return):
            outputs = [translator.expression(element) for element in statement.value.elts]
        else:
            raise ValueError(f"{FUNCTION}: no C for {ast.unparse(statement)!r}")
    body = [f"    const real {name} = {source};" for name, source in unpacked if name in translator.used]
    body += [f"    const real {name} = {value};" for name, value in lines]
    body += [f"    out[{i}] = {name};" for i, name in enumerate(outputs)]
    return ("/* M(q) (upper triangle, row-major) and C(q, q') of eq 8: model/_dynamics_generated.py's "
            f"{FUNCTION}, translated */\n"
            "static void plant_terms(const real trig[10], const real rates[4], real out[14])\n{\n"
            + "\n".join(body) + "\n}")


def mass_and_bias(c: CWriter) -> str:
    """``static void mass_and_bias(x[8], out[14])``: the loop closure (eqs 1-2), the sines and cosines, then
    plant_terms; reads the constants ``model``, ``L1`` and ``branch``. NaN where the loop cannot close."""
    sqrt, sin, cos = c.fn("sqrt"), c.fn("sin"), c.fn("cos")
    two = c.lit(2.0)
    zero = c.lit(0.0)
    return f"""{plant_terms(c)}

/* model/dynamics_compiled.py: closure (eqs 1-2) and trig for one state, then the generated terms */
static void mass_and_bias(const real x[8], real out[14])
{{
    const real L2 = model[0], L3 = model[1], L4 = model[2];
    const real c2 = {cos}(x[0]), s2 = {sin}(x[0]);
    const real bx = L1 + L2 * c2;
    const real by = L2 * s2;
    const real dx = -bx;
    const real dy = x[1] - by;
    const real dist2 = dx * dx + dy * dy;
    const real p = ((L3 * L3 - L4 * L4) + dist2) / ({two} * dist2);
    const real q2 = (L3 * L3) / dist2 - p * p;
    const real q = q2 > {zero} ? {sqrt}(q2) : {c.nan()};
    const real sigma_q = (-branch) * q;
    const real cbx = p * dx - sigma_q * dy;
    const real cby = p * dy + sigma_q * dx;
    real trig[10];
    trig[0] = s2;
    trig[1] = c2;
    trig[2] = cby / L3;
    trig[3] = cbx / L3;
    trig[4] = (cby - dy) / L4;
    trig[5] = (cbx - dx) / L4;
    trig[6] = {sin}(x[2]);
    trig[7] = {cos}(x[2]);
    trig[8] = {sin}(x[3]);
    trig[9] = {cos}(x[3]);
    plant_terms(trig, x + 4, out);
}}"""


def model_constants(c: CWriter, row) -> list:
    """The constants mass_and_bias reads, from a plant row (model/dynamics_compiled.py's PLANT_ROW_NAMES)."""
    names = ", ".join(generated.PARAM_NAMES)
    n = len(generated.PARAM_NAMES)
    return [c.array("model", row[:n], f"the controller's plant model, SI (m, kg, kg m^2, m/s^2): {names}"),
            c.array("L1", row[n], "L1, m: the fixed crank pivot A = (L1, 0)"),
            c.array("branch", row[n + 1], "assembly branch of the loop, +1 or -1 (sin(theta3 - theta4) > 0: +1)")]
