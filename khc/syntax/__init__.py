"""Parse stage: ``.kh`` text → AST with a span on every node (:mod:`khc.syntax.ast`)."""

from khc.syntax.parser import ParseResult, parse_text

__all__ = ["ParseResult", "parse_text"]
