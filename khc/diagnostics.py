"""Diagnostics as data: spans, severities, registered codes.

Every user-facing problem in a ``.kh`` file is a :class:`Diagnostic`; the renderers in
:mod:`khc.render` are the only code that formats one. Codes are registered once in
:data:`CODES` (``khc lint --list-codes`` and ``docs/diagnostics.md`` come from it) and tests
assert on codes, never on wording.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import NamedTuple


class Span(NamedTuple):
    """A region of one source file. Lines and columns are 1-based; ``end_column`` is exclusive.

    ``start``/``end`` are character offsets into the file's text (for editors). A named tuple
    rather than a frozen dataclass: immutable, ordered and hashable all the same, and the AST of
    a large world holds ~10^5 of them, which a tuple builds several times faster.
    """

    path: str
    line: int
    column: int
    end_line: int
    end_column: int
    start: int = 0
    end: int = 0

    def __str__(self) -> str:
        return f"{self.path}:{self.line}:{self.column}"

    @staticmethod
    def point(path: str, line: int, column: int, offset: int = 0) -> Span:
        return Span(path, line, column, line, column + 1, offset, offset + 1)


class Severity(enum.Enum):
    ERROR = "error"
    WARNING = "warning"
    INFO = "info"

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True, slots=True)
class Code:
    code: str
    name: str
    severity: Severity
    summary: str
    #: why the code is what it is (its severity, what it counts), for docs/diagnostics.md
    detail: str = ""


CODES: dict[str, Code] = {}


def _register(code: str, name: str, severity: Severity, summary: str, detail: str = "") -> str:
    if code in CODES:
        raise ValueError(f"diagnostic code {code} registered twice")
    CODES[code] = Code(code, name, severity, summary, detail)
    return code


E, W = Severity.ERROR, Severity.WARNING

# -- syntax (KH0xx) ------------------------------------------------------------------------
SYNTAX = _register("KH001", "syntax-error", E, "the text is not valid .kh syntax")
BAD_CHARACTER = _register("KH002", "bad-character", E, "a character that cannot start any token")
MISSING_TERMINATOR = _register("KH003", "missing-terminator", E,
                               "a statement is missing its closing ';' or a rule its '.'")
UNREADABLE = _register("KH004", "unreadable-file", E, "a source file cannot be read or decoded")
BAD_RANGE = _register("KH005", "bad-range", E,
                      "a value range whose ends do not share a prefix or run backwards")
EMPTY_FILE = _register("KH006", "empty-file", W, "a source file that declares nothing")

# -- names (KH1xx) -------------------------------------------------------------------------
UNDEFINED_RELATION = _register("KH101", "undefined-relation", E,
                               "a relation (or sort used as a relation) that is not declared")
UNDEFINED_SORT = _register("KH102", "undefined-sort", E, "a sort that is not declared")
UNDEFINED_VARIABLE = _register("KH103", "undefined-variable", E,
                               "a state variable that is not declared")
UNDEFINED_ACTION = _register("KH104", "undefined-action", E, "an action that is not declared")
UNDEFINED_VALUE = _register("KH105", "undefined-value", E,
                            "a constant that is not a value of any sort")
UNDEFINED_PARAMETER = _register("KH106", "undefined-parameter", E,
                                "a name in a probability expression that is no param or let")
DUPLICATE = _register("KH110", "duplicate-declaration", E, "a name declared twice")
DUPLICATE_VALUE = _register("KH111", "duplicate-value", E,
                            "a value listed twice, or in two sorts")
VALUES_FOR_CLOSED_SORT = _register("KH112", "values-for-closed-sort", E,
                                   "values given for a sort whose module already lists them")
RESERVED_NAME = _register("KH113", "reserved-name", E,
                          "a declaration that reuses a built-in name (int, exp, ...)")
NAME_CLASH = _register("KH114", "name-clash", E,
                       "one name used for two kinds of thing (e.g. a value and a relation)")

# -- imports and parameters (KH12x) --------------------------------------------------------
UNKNOWN_IMPORT = _register("KH120", "unknown-import", E,
                           "an imported module that is neither in stdlib/ nor at that path")
UNKNOWN_PARAMETER = _register("KH121", "unknown-parameter", E,
                              "an import sets a parameter the module does not declare")
IMPORT_CYCLE = _register("KH122", "import-cycle", E, "modules that import each other")
BAD_EXPRESSION = _register("KH123", "bad-expression", E,
                           "an expression that cannot be evaluated (division by zero, exp "
                           "overflow, a non-finite result, a circular definition)")
IMPORT_NOT_MODULE = _register("KH124", "import-not-module", E,
                              "an import names a world file rather than a module")
DUPLICATE_IMPORT = _register("KH125", "duplicate-import", W, "the same module imported twice")
PARAM_OUTSIDE_MODULE = _register("KH126", "param-outside-module", W,
                                 "a 'param' in a world, which nothing can set; use 'let'")

# -- sorts and arity (KH2xx) ---------------------------------------------------------------
ARITY = _register("KH201", "arity-mismatch", E,
                  "a relation used or given with the wrong number of arguments")
SORT_MISMATCH = _register("KH202", "sort-mismatch", E,
                          "an argument whose value is not of the declared sort")
VARIABLE_SORT_CONFLICT = _register("KH203", "variable-sort-conflict", E,
                                   "a rule variable used at positions of disjoint sorts")
FLUENT_VALUE_SORT = _register("KH205", "fluent-value-sort", E,
                              "a state variable compared with a value outside its sort")
ARITHMETIC_ON_SYMBOL = _register("KH206", "arithmetic-on-symbol", E,
                                 "arithmetic or an ordering comparison on a non-integer sort")
SORT_WITHOUT_VALUES = _register("KH207", "sort-without-values", E,
                                "a sort that a state variable or observation set uses but "
                                "no file gives values")
EMPTY_SORT = _register("KH208", "empty-sort", E, "a sort whose value list is empty")

# -- actions and variables (KH3xx) ---------------------------------------------------------
ACTION_MODIFIES_NOTHING = _register("KH301", "action-modifies-nothing", E,
                                    "an action that modifies no state variable")
ACTION_MODIFIES_SEVERAL = _register("KH302", "action-modifies-several", E,
                                    "an action that modifies more than one state variable")
VARIABLE_UNMODIFIED = _register("KH303", "variable-unmodified", E,
                                "a state variable that no action modifies")
ACTION_WITHOUT_TRANSITIONS = _register("KH304", "action-without-transitions", E,
                                       "an action with no transition entries")
VARIABLE_WITHOUT_OBSERVATIONS = _register("KH305", "variable-without-observations", E,
                                          "a state variable with no observation set")
ACTION_WITHOUT_OBSERVATIONS = _register("KH306", "action-without-observations", E,
                                        "an action with no observation entries")
NO_ACTIONS = _register("KH307", "no-actions", E, "a world that declares no action at all")
LAW_WRONG_VARIABLE = _register("KH308", "law-wrong-variable", E,
                               "a causal law changing a variable its action does not modify")
OBSERVATIONS_TWICE = _register("KH309", "observations-twice", E,
                               "two observation sets for one state variable")

# -- tables (KH4xx) ------------------------------------------------------------------------
PROBABILITY_RANGE = _register("KH401", "probability-out-of-range", E,
                              "a probability outside [0, 1]")
TABLE_EXCEEDS_ONE = _register("KH402", "table-exceeds-one", E,
                              "the entries for one action already sum to more than 1")
TRANSITION_RELATION_SORTS = _register("KH403", "transition-relation-sorts", E,
                                      "a relation in a transition table that is not over the "
                                      "action's variable's values")
OBSERVATION_RELATION_SORTS = _register("KH404", "observation-relation-sorts", E,
                                       "a relation in an observation table that is not from the "
                                       "variable's values to its observations")
ENTRY_VALUE_SORT = _register("KH405", "entry-value-sort", E,
                             "an explicit entry whose values are not the variable's")
DUPLICATE_ENTRY = _register("KH406", "duplicate-entry", W,
                            "the same relation or value pair twice in one action's table")
ZERO_PROBABILITY = _register("KH407", "zero-probability", W,
                             "an entry with probability 0, which has no effect")

# -- rules and dynamics (KH5xx) ------------------------------------------------------------
UNSAFE_VARIABLE = _register("KH501", "unsafe-variable", E,
                            "a rule variable not bound by a positive body literal")
HEAD_NOT_RELATION = _register("KH502", "head-not-derivable", E,
                              "a rule head that is a sort, a state variable or a builtin")
UNDEFINED_DEFINED_FLUENT = _register("KH503", "defined-fluent-without-rule", W,
                                     "a defined fluent that no rule defines (always false)")
FLUENT_IN_STATIC_RULE = _register("KH504", "fluent-in-static-rule", E,
                                  "a ':-' rule (a static relation) that reads the state; "
                                  "use 'if' for defined fluents")
DEFINED_FLUENT_ARITY = _register("KH505", "defined-fluent-arity", E,
                                 "a defined fluent used with the wrong number of arguments")
NEGATED_FLUENT_UNSAFE = _register("KH506", "negation-cycle", E,
                                  "relations that depend on their own negation (not stratified)")

# -- hierarchy (KH6xx) ---------------------------------------------------------------------
HIERARCHY_UNKNOWN_VARIABLE = _register("KH601", "hierarchy-unknown-variable", E,
                                       "the hierarchy is over a name that is no state variable")
HIERARCHY_CYCLE = _register("KH602", "hierarchy-cycle", E, "hierarchy pairs that form a cycle")
HIERARCHY_TWO_PARENTS = _register("KH603", "hierarchy-two-parents", E,
                                  "a value with more than one parent")
HIERARCHY_ORPHAN = _register("KH604", "hierarchy-orphan", E,
                             "a value of the hierarchy's variable with no parent")
HIERARCHY_UNUSED_ABSTRACT = _register("KH605", "hierarchy-unused-abstract", E,
                                      "an abstract value with no children")
HIERARCHY_UNKNOWN_VALUE = _register("KH606", "hierarchy-unknown-value", E,
                                    "a hierarchy pair naming a value that is neither concrete "
                                    "nor abstract")
HIERARCHY_UNBALANCED = _register("KH607", "hierarchy-unbalanced", E,
                                 "values of the variable at different depths of the tree")
NO_HIERARCHY = _register("KH608", "no-hierarchy", W,
                         "a world without a hierarchical function (only a flat POMDP)")
HIERARCHY_CONCRETE_PARENT = _register("KH609", "hierarchy-concrete-parent", E,
                                      "a concrete value used as a parent")
HIERARCHY_TWICE = _register("KH610", "hierarchy-twice", E, "two hierarchical functions")
ABSTRACT_IS_CONCRETE = _register("KH611", "abstract-is-concrete", E,
                                 "an abstract value that is also a concrete value")

# -- warnings about unused things (KH7xx) ----------------------------------------------------
UNUSED_RELATION = _register("KH701", "unused-relation", W, "a relation nothing uses")
UNUSED_PARAMETER = _register("KH702", "unused-parameter", W, "a param or let nothing uses")
UNUSED_SORT = _register("KH703", "unused-sort", W, "a sort nothing uses")
REFLEXIVE_PAIR = _register("KH704", "reflexive-pair", W,
                           "a neighbourhood pair (x, x), usually a data error")
UNUSED_DEFINED_FLUENT = _register("KH705", "unused-defined-fluent", W,
                                  "a defined fluent nothing reads")
DUPLICATE_PAIR = _register("KH706", "duplicate-pair", W, "the same pair listed twice")

# -- grounding (KH8xx): what clingo finds in the lowered program --------------------------------
EMPTY_RELATION = _register("KH801", "empty-relation", W,
                           "a relation that no pair and no rule gives any tuple (always false)")
ASP_ERROR = _register("KH802", "asp-error", E, "the ASP solver rejects a rule")
ASP_WARNING = _register("KH803", "asp-warning", W, "the ASP solver warns about a rule")
DISCONNECTED_STATES = _register(
    "KH804", "disconnected-states", W,
    "states that cannot all reach each other under the world's actions: the world falls into "
    "parts",
    "Computed on the weighed bottom POMDP, so executability conditions and state constraints "
    "count as they do for planning; the parts are the strongly connected components of its "
    "possible transitions. The message gives each part's size and first states; the notes "
    "give the tuples of the transition entries' relations that would join two parts but that "
    "no transition uses (with the condition that forbids them), or, when there are none, the "
    "world's pairs statements to add a joining pair to. A warning, not an error: a world cut "
    "in two, or one whose parts are joined one way only (an irreversible action), is still a "
    "well-defined POMDP, and requests inside one part plan and run as in any other world; "
    "`khc run` refuses a request whose start cannot reach its goal (exit 1, docs/run.md). "
    "docs/semantics.md, \"Connectivity\", has the reasons.")

SPLIT_NODE = _register(
    "KH805", "split-node", W,
    "a node of the state space tree whose states cannot all reach each other without leaving it",
    "Checked, on the weighed bottom POMDP, for every node of a world whose states are all "
    "mutually reachable (else KH804 says more): an abstract value, with the other variables' "
    "values in a world of several (`A4-box`: the states under A4 where the box is held). The "
    "states under the node, with only the transitions that stay among them, fall into parts: "
    "values joined only through another node, or, with several variables, only while another "
    "variable holds another value (the cells joined only by putting the box down). HP plans "
    "inside a node over its children and their neighbours, so khc plans the parts as separate "
    "nodes with the node's parent, named NODE#1, NODE#2, ... in the order of their first state "
    "(`S2#1`, `A4-box#1`: the names a run's trace and `khc inspect --format json` show; "
    "docs/hierarchy.md, \"Split nodes\"). A warning: the world compiles and runs. The message "
    "names the parts; if they belong together, regroup the values under the abstract value, or "
    "add the pair (or lift the condition) that joins them inside the node.")

NON_GRID_PAIRS = _register(
    "KH806", "non-grid-pairs", W,
    "neighbourhood pairs that cannot all lie on one grid (khc show)",
    "Reported by `khc show`, not by `khc lint`: a world of one state variable whose values the "
    "navigation module's grid relations (`is_above` and `is_at_right`) relate "
    "is drawn on a grid found from its pairs, no coordinates written (docs/show.md, \"How the "
    "grid is found\"). Each pair puts one cell next to another; the pairs are placed in the "
    "order they are written, and the first one that contradicts those before it (A above B "
    "and B above A, a cycle of moves that does not close, two cells on one place) is reported "
    "at its span, with a note at the pair that placed the cell first. A warning: the world is "
    "still a well-defined POMDP (a grid is not required), and `khc show` draws it as a graph "
    "of its most likely transitions instead.")

# -- weighing (KH9xx): the bottom POMDP's probabilities ------------------------------------------
TRANSITION_ROW_SUM = _register("KH901", "transition-row-sum", E,
                               "the probabilities of an action's outcomes in a state do not sum "
                               "to 1 (and the KB does not renormalise transitions)")
OBSERVATION_ROW_SUM = _register("KH902", "observation-row-sum", E,
                                "the observation probabilities after an action do not sum to 1 "
                                "(and the KB does not renormalise observations)")
UNWEIGHED_OUTCOME = _register("KH903", "unweighed-outcome", W,
                              "an outcome the dynamics allow but no table entry weighs: dropped")
ENTRY_OVERRIDES_RELATION = _register("KH904", "entry-overrides-relation", W,
                                     "an explicit value entry replaces what relation entries "
                                     "give the same pair")
ALL_OUTCOMES_EXCLUDED = _register("KH905", "all-outcomes-excluded", E,
                                  "an executable action whose every outcome breaks a state "
                                  "constraint")
NO_STATES = _register("KH906", "no-states", E, "the state constraints rule out every state")
CONFLICTING_LAWS = _register("KH907", "conflicting-laws", E,
                             "deterministic laws that give one variable two values at once")
UNUSED_ENTRY = _register("KH908", "unused-entry", W,
                         "a table entry that weighs no transition or observation of the world")
STATE_SPACE_TOO_LARGE = _register(
    "KH909", "state-space-too-large", E,
    "a world whose state space (the product of its variables' value counts) is larger than "
    "khc enumerates",
    "Checked before grounding, from the sorts alone, so a world that would not fit in memory "
    "is refused in a moment with its computed size rather than after minutes of grounding or "
    "an out-of-memory kill. The limit (50,000,000 states) is khc.weigh.MAX_PRODUCT; the "
    "message gives the product and each variable's count.")

del E, W


@dataclass(frozen=True, slots=True)
class Note:
    message: str
    span: Span | None = None


@dataclass(frozen=True, slots=True)
class Diagnostic:
    code: str
    message: str
    span: Span
    notes: tuple[Note, ...] = ()
    hint: str | None = None
    severity: Severity = field(default=Severity.ERROR)

    @staticmethod
    def make(code: str, message: str, span: Span, *, notes: tuple[Note, ...] = (),
             hint: str | None = None) -> Diagnostic:
        return Diagnostic(code, message, span, notes, hint, CODES[code].severity)

    @property
    def is_error(self) -> bool:
        return self.severity is Severity.ERROR

    def sort_key(self) -> tuple:
        return (self.span.path, self.span.line, self.span.column, self.code, self.message)


def did_you_mean(name: str, candidates, cutoff: float = 0.6) -> str | None:
    """A hint naming the closest candidate, or None (difflib's ratio, at least ``cutoff``).
    Candidates may be integers (a sort's values: ``sort load = 25;``); they are compared as
    written."""
    import difflib

    close = difflib.get_close_matches(str(name), sorted({str(c) for c in candidates}), n=1,
                                      cutoff=cutoff)
    return f"did you mean '{close[0]}'?" if close else None
