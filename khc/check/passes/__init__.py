"""The checker's passes, one module each, each exporting the function its module is named
after. :data:`khc.check.checker.PASSES` lists their order over one
:class:`khc.check.context.Context`; :data:`khc.check.checker.GROUNDED_PASSES` lists the
passes that need the grounded world, over a :class:`khc.check.context.Grounded`, run by
:func:`khc.pipeline.bottom_pomdp` once grounding found no errors.
"""
