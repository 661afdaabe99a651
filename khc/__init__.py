"""khc: compile knowledge bases about a robot and its world into hierarchies of POMDPs."""

__version__ = "0.1.0"


def compile_file(path, *, jobs: int = 1, cache_dir=True, **options):
    """Compile a ``.kh`` world into its :class:`~khc.hierarchy.build.Hierarchy`.

    ``options`` are the fields of :class:`khc.hierarchy.build.Options` (solver, time_limit,
    precision, r_plus, r_minus, discount, simulations, max_steps, seed, ...). Raises
    :class:`khc.hierarchy.compile.CompileError` (with ``.diagnostics``) when the KB has errors.
    """
    from khc.hierarchy.compile import compile_world, options_from

    return compile_world(path, options_from(**options), jobs=jobs, cache_dir=cache_dir).hierarchy


def load(path):
    """Load a ``.hpomdp`` artefact (never executes code from it): the bottom POMDP and the
    levels are read and verified now, each abstract action when it is first used
    (docs/hierarchy.md, "The artefact")."""
    from khc.hierarchy.load import load as _load

    return _load(path)


def plan(h, goal, *, start=None, belief=None, max_steps=None, confidence=None, cache=None,
         **execution):
    """A hierarchical policy for ``goal`` in the hierarchy ``h`` (from :func:`load` or
    :func:`compile_file`): ``act()``, ``observe(o)``, ``done``; the keywords are those of
    :func:`khc.run.policy.request`, which this is (``interrupt``, ``abstract_arrival``: how
    abstract actions end).

    >>> # policy = khc.plan(khc.load("world.hpomdp"), "C12", start="C1")
    """
    from khc.run.policy import request as _request

    return _request(h, goal, start=start, belief=belief, max_steps=max_steps,
                    confidence=confidence, cache=cache, **execution)
