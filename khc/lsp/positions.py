"""The one place where khc positions and LSP positions meet.

khc spans are 1-based lines and columns counted in Python characters (code points), with
character offsets ``start``/``end`` (:class:`khc.diagnostics.Span`). LSP positions are 0-based
lines and characters counted in UTF-16 code units. A character outside the Basic Multilingual
Plane (an emoji in a comment) is one Python character and two UTF-16 units.

Pure Python, no pygls: positions are ``(line, character)`` tuples here; the server wraps them.
"""

from __future__ import annotations

from bisect import bisect_right

from khc.diagnostics import Span

Position = tuple[int, int]  # LSP: 0-based line, UTF-16 character
Range = tuple[Position, Position]


def _utf16_len(s: str) -> int:
    if s.isascii():
        return len(s)
    return len(s) + sum(1 for c in s if ord(c) > 0xFFFF)


class LineIndex:
    """Line starts of one text, for converting between offsets, khc columns and LSP positions."""

    def __init__(self, text: str) -> None:
        self.text = text
        starts = [0]
        find = text.find
        i = find("\n")
        while i != -1:
            starts.append(i + 1)
            i = find("\n", i + 1)
        self.starts = starts

    def _line_text(self, line0: int) -> str:
        start = self.starts[line0]
        end = self.starts[line0 + 1] - 1 if line0 + 1 < len(self.starts) else len(self.text)
        return self.text[start:end]

    # -- khc (1-based line, 1-based column in characters) → LSP ---------------------------
    def position(self, line: int, column: int) -> Position:
        """khc's 1-based ``line``/``column`` → LSP position (clamped to the text)."""
        if line < 1:
            return (0, 0)
        if line > len(self.starts):
            last = len(self.starts) - 1
            return (last, _utf16_len(self._line_text(last)))
        line0 = line - 1
        text = self._line_text(line0)
        col = min(max(column - 1, 0), len(text))
        return (line0, _utf16_len(text[:col]))

    def range(self, span: Span) -> Range:
        """A span → LSP range (``end_column`` is exclusive in both)."""
        return (self.position(span.line, span.column),
                self.position(span.end_line, span.end_column))

    # -- character offsets ------------------------------------------------------------------
    def offset_position(self, offset: int) -> Position:
        offset = min(max(offset, 0), len(self.text))
        line0 = bisect_right(self.starts, offset) - 1
        start = self.starts[line0]
        return (line0, _utf16_len(self.text[start:offset]))

    def offset(self, position: Position) -> int:
        """LSP position → character offset into the text (clamped to the line)."""
        line0, char16 = position
        if line0 < 0:
            return 0
        if line0 >= len(self.starts):
            return len(self.text)
        start = self.starts[line0]
        text = self._line_text(line0)
        if text.isascii():
            return start + min(char16, len(text))
        units = 0
        for i, c in enumerate(text):
            if units >= char16:
                return start + i
            units += 2 if ord(c) > 0xFFFF else 1
        return start + len(text)
