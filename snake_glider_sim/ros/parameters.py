"""Parameter rules shared by the nodes: one table per node checks start-up values, params
files and set_parameters alike (:class:`ParameterRule`, :func:`check_rule`), the descriptors
ROS tools show, and the gust specifications of the sim's ``gusts`` parameter and glide's --gust.
"""
from __future__ import annotations

from dataclasses import dataclass

# (most gusts one simulator holds at a time: the model's rule, model.wind_schedule)
from snake_glider_sim.model.wind_schedule import MAX_GUSTS

#: Direction keywords of a gust specification (parse_gusts), resolved against the heading h
#: of the run's initial state (the direction of its horizontal centre-of-mass velocity):
#: lateral = horizontal, 90 deg left of h, (-sin h, cos h, 0); vertical = up, (0, 0, 1); a
#: leading '-' reverses either (-lateral: to the right, -vertical: a down-gust).
GUST_DIRECTIONS = ("lateral", "vertical")
GUST_SYNTAX = ("PEAK,LENGTH,DIRECTION,START (m/s, m, lateral|vertical|-lateral|-vertical|X:Y:Z, "
               "s of sim time), several separated by ';'; or PEAK,LENGTH,X,Y,Z,START")


def parse_gusts(text, what="gusts"):
    """The gusts of a specification string (the sim's ``gusts`` parameter, glide's --gust):
    a list of (peak_m_s, length_m, direction, start_s), ``direction`` a keyword of
    GUST_DIRECTIONS (with an optional leading '-') or an (x, y, z) tuple. The syntax only;
    the values are checked by model.wind.Gust (check_gusts). ModelInputError naming the
    problem otherwise."""
    from snake_glider_sim.model import ModelInputError

    if not isinstance(text, str):
        raise ModelInputError(f"{what} must be a string ({GUST_SYNTAX})")
    items = [item.strip() for item in text.split(";")]
    items = [item for item in items if item]
    if len(items) > MAX_GUSTS:
        raise ModelInputError(f"{what}: at most {MAX_GUSTS} gusts, got {len(items)}")
    out = []
    for k, item in enumerate(items):
        where = f"{what}: gust {k + 1} {item[:40]!r}"
        fields = [f.strip() for f in item.split(",")]
        if len(fields) == 6:
            fields = [fields[0], fields[1], ":".join(fields[2:5]), fields[5]]
        if len(fields) != 4:
            raise ModelInputError(f"{where} must be {GUST_SYNTAX}")
        numbers = []
        for name, f in zip(("PEAK", "LENGTH", "START"), (fields[0], fields[1], fields[3])):
            try:
                numbers.append(float(f))
            except ValueError:
                raise ModelInputError(f"{where}: {name} {f[:20]!r} is not a number") from None
        d = fields[2].lower()
        if d.lstrip("-") in GUST_DIRECTIONS and d.count("-") <= 1:
            direction = d
        else:
            parts = d.split(":")
            try:
                direction = tuple(float(v) for v in parts)
            except ValueError:
                direction = ()
            if len(direction) != 3:
                raise ModelInputError(f"{where}: DIRECTION {fields[2][:20]!r} must be lateral, "
                                      "vertical (either with a leading '-') or X:Y:Z")
        out.append((numbers[0], numbers[1], direction, numbers[2]))
    return out


def gust_direction(direction, heading_rad):
    """Inertial (x, y, z) of a parsed gust direction for a run whose initial heading is
    ``heading_rad`` (see GUST_DIRECTIONS)."""
    import math

    if not isinstance(direction, str):
        return tuple(direction)
    sign = -1.0 if direction.startswith("-") else 1.0
    if direction.lstrip("-") == "vertical":
        return (0.0, 0.0, sign)
    return (-sign * math.sin(heading_rad), sign * math.cos(heading_rad), 0.0)


def check_gusts(parsed, heading_rad=0.0, what="gusts"):
    """model.wind.Gust objects of parse_gusts' output (ModelInputError names the gust)."""
    from snake_glider_sim.model import ModelInputError
    from snake_glider_sim.model.wind import Gust

    gusts = []
    for k, (peak, length, direction, start) in enumerate(parsed):
        try:
            gusts.append(Gust(start, peak, length, gust_direction(direction, heading_rad)))
        except ModelInputError as exc:
            raise ModelInputError(f"{what}: gust {k + 1}: {exc}") from None
    return gusts


# ---------------------------------------------------------------------------- parameter rules
# The controller nodes' parameters (snake_glider_control), by the same rules as
# the simulator's (ros.sim_parameters): one table per node checks start-up values,
# params files and set_parameters alike.


@dataclass(frozen=True)
class ParameterRule:
    """One node parameter: its default, meaning, allowed values and what a change at run
    time does.

    The type is the default's (bool, int or float: an int is not taken for a float, as
    rclpy does not either; str). Numbers must be finite and lie in lo..hi when given
    (``zero``: exactly 0 is allowed too, with this meaning, e.g. "from the state"); strings
    in ``choices`` when given. ``runtime``: None = a change through set_parameters is applied
    at once (the node rebuilds what depends on it); a string = the change is refused with
    this reason."""

    default: object
    description: str
    lo: float = None
    hi: float = None
    unit: str = ""
    zero: str = ""
    choices: tuple = ()
    runtime: str = None


#: Longest string parameter value of a rule (characters).
MAX_RULE_STRING = 4096


def _shown(value):
    """repr of a value for an error message, cut short (a parameter may be megabytes)."""
    r = repr(value)
    return r if len(r) <= 60 else r[:57] + "..."


def check_rule(rules, name, value, what="parameter"):
    """``value`` (as its rule's type) if ``rules[name]`` allows it, else ModelInputError
    naming ``what name``, the allowed range and the value (one line)."""
    import math

    from snake_glider_sim.model import ModelInputError

    rule = rules[name]
    d = rule.default
    unit = f" {rule.unit}" if rule.unit else ""
    if isinstance(d, bool):
        if not isinstance(value, bool):
            raise ModelInputError(f"{what} {name} must be true or false, got {_shown(value)}")
        return value
    if isinstance(d, (int, float)):
        integer = isinstance(d, int)
        kind = "an integer" if integer else "a number"
        if rule.lo is not None:
            rng = f"{rule.lo:g}..{rule.hi:g}{unit}"
            rng = f"0 ({rule.zero}) or {kind} in {rng}" if rule.zero else f"{kind} in {rng}"
        else:
            rng = kind + unit
        if isinstance(value, bool) or not isinstance(value, int if integer else (int, float)):
            raise ModelInputError(f"{what} {name} must be {rng}, got {_shown(value)}")
        if rule.lo is not None:
            ok = math.isfinite(value) and (rule.lo <= value <= rule.hi or
                                           (bool(rule.zero) and value == 0))
            if not ok:
                raise ModelInputError(f"{what} {name} must be {rng}, got {_shown(value)}")
        return value
    if not isinstance(value, str):
        raise ModelInputError(f"{what} {name} must be a string, got {_shown(value)}")
    if rule.choices and value not in rule.choices:
        raise ModelInputError(f"{what} {name} must be one of {rule.choices}, got "
                              f"{_shown(value)}")
    if len(value) > MAX_RULE_STRING or "\0" in value:
        raise ModelInputError(f"{what} {name} must be a string of at most {MAX_RULE_STRING} "
                              "characters without NUL")
    return value


def parameter_descriptor(default, description, lo=None, hi=None, zero=False, choices=(),
                         read_only=False, unit=""):
    """The rcl_interfaces/ParameterDescriptor that describes a node parameter to ROS tools
    (``ros2 param describe``, rqt): type (the default's), description (with the unit),
    range (FloatingPointRange / IntegerRange over lo..hi, widened to 0 when ``zero`` allows
    it; rclpy then refuses a value of the parameter's type outside it), the allowed strings
    as additional constraints, read_only for parameters read at start-up only. Dynamic
    typing stays on: an integer given for a number reaches the node's own rule."""
    from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                    ParameterType)

    types = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
             float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING,
             list: ParameterType.PARAMETER_STRING_ARRAY}
    d = ParameterDescriptor(type=types[type(default)],
                            description=description + (f" ({unit})" if unit else ""),
                            read_only=bool(read_only), dynamic_typing=True)
    if lo is not None and hi is not None and not isinstance(default, bool):
        low = min(lo, 0) if zero else lo
        if isinstance(default, int):
            d.integer_range = [IntegerRange(from_value=int(low), to_value=int(hi), step=1)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(low),
                                                         to_value=float(hi), step=0.0)]
        if zero:
            d.additional_constraints = f"{lo:g}..{hi:g}, or exactly 0 ({zero})" \
                if isinstance(zero, str) else f"{lo:g}..{hi:g}, or exactly 0"
    if choices:
        d.additional_constraints = "one of: " + ", ".join(map(str, choices))
    if read_only:
        d.additional_constraints = (d.additional_constraints + "; " if
                                    d.additional_constraints else "") + \
            "read at start-up only (restart the node with the new value)"
    return d


def describe_parameters(node, descriptors):
    """Give the declared parameters their full descriptors (name -> ParameterDescriptor),
    once their start-up values have been checked by the node's own rules: declared first
    with a description only, so that a bad start-up value gets the rule's one-line message
    rather than rclpy's."""
    for name, descriptor in descriptors.items():
        node.set_descriptor(name, descriptor)


def declare_rules(node, rules):
    """Declare every parameter of ``rules`` on ``node`` (with its description) and return
    their start-up values, each checked by check_rule (ModelInputError: run_node prints it as
    one line and exits 2). Declared with dynamic typing: the type is the rule's to check
    (an integer where a number is expected is taken; any other type is refused by the rule,
    naming the parameter and its range), at start-up and at run time alike."""
    from rcl_interfaces.msg import ParameterDescriptor

    for name, rule in rules.items():
        if not node.has_parameter(name):
            node.declare_parameter(name, rule.default,
                                   ParameterDescriptor(description=rule.description,
                                                       dynamic_typing=True))
    values = {name: check_rule(rules, name, node.get_parameter(name).value) for name in rules}
    describe_parameters(node, {name: parameter_descriptor(
        rule.default, rule.description, rule.lo, rule.hi, rule.zero, rule.choices,
        read_only=rule.runtime is not None, unit=rule.unit) for name, rule in rules.items()})
    return values


def changes_by_rules(rules, current, params):
    """The changes a set_parameters request asks of a node with these rules: ``(changed,
    reason)``, ``changed`` a dict name -> checked new value (only those that differ from
    ``current``), ``reason`` None or why the whole request is refused (a value outside its
    rule, or a parameter that cannot change at run time). Parameters not in ``rules`` (those
    rclpy declares itself) are left to rclpy."""
    from snake_glider_sim.model import ModelInputError

    changed = {}
    for p in params:
        if p.name not in rules:
            continue
        try:
            value = check_rule(rules, p.name, p.value)
        except ModelInputError as exc:
            return {}, str(exc)
        if value == current[p.name] and type(value) is type(current[p.name]):
            continue
        if rules[p.name].runtime is not None:
            return {}, rules[p.name].runtime
        changed[p.name] = value
    return changed, None
