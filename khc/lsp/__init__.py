"""Editor support: ``khc lsp``, a language server for ``.kh`` files.

Only :mod:`khc.lsp.server` imports pygls (an optional extra: ``pip install khc[lsp]``);
:mod:`khc.lsp.positions` (UTF-16 positions), :mod:`khc.lsp.index` (the symbol index) and
:mod:`khc.lsp.features` (hover, completion, outline, fixes as data) are plain Python.
"""
