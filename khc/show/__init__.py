"""``khc show``: pictures of a world and of its runs (docs/show.md).

:mod:`khc.show.layout` places a world's bottom states (a grid found from its neighbourhood
pairs, or a graph of its most likely transitions), :mod:`khc.show.trace` reads a
``khc run --trace`` file and replays its beliefs; the renderers draw them. The two
foundation modules import neither matplotlib nor networkx at import time.
"""
