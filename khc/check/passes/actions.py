"""Pass 6, actions and variables: how actions, variables and observation sets fit together.

Reads: ``actions``, ``variables``, ``obs``, ``sort_decl``, ``sort_values``, ``written``.
Writes: ``resolved_actions``; diagnostics.
"""

from __future__ import annotations

from khc import diagnostics as D
from khc import kb as K
from khc.check.context import Context
from khc.diagnostics import Note


def actions(ctx: Context) -> None:
    """Each action modifies exactly one declared variable and (in a world, or where any of its
    tables is written) has its tables; each variable is modified by an action and has an
    observation set; a world has actions, and values for the sorts its variables are over.

    Example: ``action up modifies robot_loc;`` gives ``ctx.resolved_actions["up"] ==
    Action("up", "robot_loc", span)``.
    """
    out = ctx.resolved_actions
    modified: set[str] = set()
    for name, (n, modifies) in ctx.actions.items():
        if not modifies:
            ctx.err(D.ACTION_MODIFIES_NOTHING, f"action '{name}' modifies no state variable",
                     n.span, hint=f"write 'action {name} modifies VARIABLE;'")
            continue
        if len(modifies) > 1:
            ctx.err(D.ACTION_MODIFIES_SEVERAL, f"action '{name}' modifies "
                     f"{len(modifies)} variables; each action modifies exactly one",
                     modifies[1].span, hint="split it into one action per variable")
            continue
        m = modifies[0]
        if m.text not in ctx.variables:
            ctx.undefined(m, D.UNDEFINED_VARIABLE, "state variable", ctx.variables)
            continue
        modified.add(m.text)
        out[name] = K.Action(name, m.text, n.span)
        has_obs = m.text in ctx.obs
        transitions_written = name in ctx.written["transition"]
        observations_written = name in ctx.written["observation"]
        if ctx.kind == "world" or transitions_written or observations_written:
            if not transitions_written:
                ctx.err(D.ACTION_WITHOUT_TRANSITIONS, f"action '{name}' has no transition "
                         "entries", n.span, hint=f"add 'transition {name}: RELATION = p;'")
            if not observations_written and has_obs:
                ctx.err(D.ACTION_WITHOUT_OBSERVATIONS, f"action '{name}' has no observation "
                         "entries", n.span, hint=f"add 'observation {name}: RELATION = p;'")
    for name, decl in ctx.variables.items():
        if name not in modified and not any(  # an action listing it, even wrongly
                any(m.text == name for m in mods) for _, mods in ctx.actions.values()):
            ctx.err(D.VARIABLE_UNMODIFIED, f"no action modifies state variable '{name}'",
                     decl.name.span)
        if name not in ctx.obs:
            ctx.err(D.VARIABLE_WITHOUT_OBSERVATIONS, f"state variable '{name}' has no "
                     "observation set", decl.name.span, hint=f"add 'obs {name} : SORT;'")
    if ctx.kind == "world" and not ctx.actions and ctx.root.statements:
        ctx.err(D.NO_ACTIONS, "this world declares no actions (import a module?)",
                 ctx.root.header.span if ctx.root.header else ctx.root.span)
    if ctx.kind == "world":
        reported: set[str] = set()  # one diagnostic per sort, however many uses it has
        for name, decl in ctx.variables.items():
            for sort_name in (decl.sort, ctx.obs[name].sort if name in ctx.obs else None):
                if sort_name is None or sort_name.text == K.INT_SORT:
                    continue
                if sort_name.text in ctx.sort_decl and sort_name.text not in \
                        ctx.sort_values and sort_name.text not in reported:
                    reported.add(sort_name.text)
                    where = ctx.in_root(sort_name.span)
                    ctx.err(D.SORT_WITHOUT_VALUES, f"sort '{sort_name.text}' has no values",
                             where, hint=f"the world gives them: 'values {sort_name.text} = "
                             "...;'", notes=[] if where is sort_name.span else
                             [Note(f"'{name}' is over '{sort_name.text}' here", sort_name.span)])
