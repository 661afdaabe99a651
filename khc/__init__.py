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
