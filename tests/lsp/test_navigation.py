"""Definition, references, hover, completion and symbols on paper12 and stdlib navigation."""

from __future__ import annotations

import pytest
import pytest_asyncio
from lsprotocol import types as T

from tests.lsp.lspclient import ROOT, Docs, line_of, position_of, uri

pytestmark = pytest.mark.asyncio(loop_scope="module")

PAPER = ROOT / "examples" / "paper12.kh"
NAV = ROOT / "stdlib" / "navigation.kh"


@pytest_asyncio.fixture(scope="module", loop_scope="module")
async def opened(client):
    docs = Docs(client)
    for p in (PAPER, NAV):
        docs.open(p)
        await docs.pull(p)
    yield docs


def td(path):
    return T.TextDocumentIdentifier(uri=uri(path))


async def definition(client, path, needle, nth=0, offset=1):
    return await client.text_document_definition_async(
        T.DefinitionParams(text_document=td(path), position=position_of(path, needle, nth, offset)))


async def test_definition_of_relation_in_a_table(client, opened):
    locs = await definition(client, NAV, "transition up: go_up", offset=len("transition up: g"))
    assert [(loc.uri, loc.range.start.line) for loc in locs] == \
        [(uri(NAV), line_of(NAV, "relation go_up("))]
    assert locs[0].range.start.character == len("relation ")


async def test_definition_of_relation_from_the_world_goes_into_stdlib(client, opened):
    locs = await definition(client, PAPER, "pairs is_above", offset=len("pairs is_"))
    assert [(loc.uri, loc.range.start.line) for loc in locs] == \
        [(uri(NAV), line_of(NAV, "relation is_above("))]


async def test_definition_of_a_value_in_a_pair_goes_to_its_range(client, opened):
    locs = await definition(client, PAPER, "(C12, S6)")
    assert len(locs) == 1
    loc = locs[0]
    assert loc.uri == uri(PAPER) and loc.range.start.line == line_of(PAPER, "values cell = C1..C12")
    text = PAPER.read_text().splitlines()[loc.range.start.line]
    assert text[loc.range.start.character:loc.range.end.character] == "C1..C12"


async def test_definition_of_an_abstract_value(client, opened):
    locs = await definition(client, PAPER, "(S6, R3)", offset=2)
    assert locs[0].range.start.line == line_of(PAPER, "abstract S1..S6")


async def test_definition_of_action_variable_sort_param_module(client, opened):
    act = await definition(client, NAV, "up may cause", offset=0)
    assert act[0].range.start.line == line_of(NAV, "action up, down")
    var = await definition(client, NAV, "modifies robot_loc", offset=len("modifies r"))
    assert var[0].range.start.line == line_of(NAV, "var robot_loc")
    sort = await definition(client, NAV, "var robot_loc : cell", offset=len("var robot_loc : c"))
    assert sort[0].range.start.line == line_of(NAV, "sort cell;")
    param = await definition(client, NAV, "go_up = p_move", offset=len("go_up = p"))
    assert param[0].range.start.line == line_of(NAV, "param p_move")
    arg = await definition(client, PAPER, "sigma = 0.5", offset=1)  # an import argument
    assert (arg[0].uri, arg[0].range.start.line) == (uri(NAV), line_of(NAV, "param sigma"))
    mod = await definition(client, PAPER, "import navigation", offset=len("import n"))
    assert mod[0].uri == uri(NAV) and mod[0].range.start.line == line_of(NAV, "module navigation")
    fluent_sort = await definition(client, NAV, "cell(X).", offset=1)  # a sort as a relation
    assert fluent_sort[0].range.start.line == line_of(NAV, "sort cell;")


async def test_definition_of_a_rule_variable(client, opened):
    locs = await definition(client, NAV, "go_up(X, Y) :- is_above(Y, X)",
                            offset=len("go_up(X, Y) :- is_above(Y, X"))
    assert locs[0].range.start == position_of(NAV, "go_up(X, Y) :- is_above", offset=6)


async def test_references_of_is_above(client, opened):
    locs = await client.text_document_references_async(T.ReferenceParams(
        text_document=td(NAV), position=position_of(NAV, "relation is_above", offset=len("relation is")),
        context=T.ReferenceContext(include_declaration=True)))
    got = sorted((loc.uri, loc.range.start.line, loc.range.start.character) for loc in locs)
    expected = sorted([
        (uri(NAV), line_of(NAV, "relation is_above("), len("relation ")),
        (uri(NAV), line_of(NAV, "go_up(X, Y) :-"), len("go_up(X, Y) :- ")),
        (uri(NAV), line_of(NAV, "go_down(X, Y) :-"), len("go_down(X, Y) :- ")),
        (uri(PAPER), line_of(PAPER, "pairs is_above"), len("pairs ")),
    ])
    assert got == expected
    without = await client.text_document_references_async(T.ReferenceParams(
        text_document=td(NAV), position=position_of(NAV, "relation is_above", offset=len("relation is")),
        context=T.ReferenceContext(include_declaration=False)))
    assert len(without) == 3


async def test_references_of_a_value(client, opened):
    locs = await client.text_document_references_async(T.ReferenceParams(
        text_document=td(PAPER), position=position_of(PAPER, "(C12, S6)", offset=1),
        context=T.ReferenceContext(include_declaration=True)))
    lines = sorted(loc.range.start.line for loc in locs)
    # the range that declares it, one is_at_right pair, one is_above pair, one is_in pair
    assert lines == sorted([line_of(PAPER, "values cell"), line_of(PAPER, "pairs is_above"),
                            line_of(PAPER, "    (C4, C3)"), line_of(PAPER, "    (C7, S4)")])


async def hover(client, path, needle, offset=1, nth=0):
    h = await client.text_document_hover_async(
        T.HoverParams(text_document=td(path), position=position_of(path, needle, nth, offset)))
    assert h is not None
    return h.contents.value


async def test_hover_on_an_action(client, opened):
    text = await hover(client, NAV, "transition right", offset=len("transition r"))
    assert "action `right`, modifies `robot_loc` : `cell`" in text
    assert "**transition** (2 entries, sum 1):" in text
    assert "`go_right = 0.9`" in text and "`current_cell = 0.1`" in text
    assert "**observation** (9 entries, sum 1):" in text
    # from the world too: the KB there is paper12's (navigation imported with sigma = 0.5)
    world = await hover(client, PAPER, "(C2, C1)", offset=1)
    assert "value `C2` of sort `cell`" in world


async def test_hover_on_a_value_and_others(client, opened):
    text = await hover(client, PAPER, "(C12, S6)")
    assert text.startswith("value `C12` of sort `cell`")
    assert "values cell = C1..C12;" in text
    var = await hover(client, NAV, "robot_loc = Y", offset=0)
    assert "state variable `robot_loc` : `cell`, observed as `cell`" in var
    assert "modified by `up`, `down`, `left`, `right`" in var
    rel = await hover(client, NAV, "go_left(Z, Y)", offset=0)
    assert rel.startswith("relation `go_left`(cell, cell)")
    sort = await hover(client, PAPER, "values cell", offset=len("values c"))
    assert sort.startswith("sort `cell` (12 values)")


async def complete(client, path, text, position):
    docs_text = text
    del docs_text
    r = await client.text_document_completion_async(T.CompletionParams(text_document=td(path), position=position))
    return [i.label for i in r.items]


async def test_completion_of_relations_in_a_table(client, tmp_path):
    docs = Docs(client)
    path = tmp_path / "w.kh"
    text = PAPER.read_text() + "\ntransition up: go_"
    path.write_text(text)
    docs.open(path, text)
    await docs.pull(path)
    end = T.Position(text.count("\n"), len(text.rsplit("\n", 1)[1]))
    labels = await complete(client, path, text, end)
    assert "go_up" in labels and "current_cell" in labels and "see_up_left" in labels
    assert "has_up" not in labels  # unary: not a relation over (cell, cell)
    assert "robot_loc" not in labels and "up" not in labels
    # a value where a value fits: in a pair, in a value entry
    text2 = PAPER.read_text() + "\npairs is_above = {(C1, "
    docs.change(path, text2)
    await docs.pull(path)
    end = T.Position(text2.count("\n"), len(text2.rsplit("\n", 1)[1]))
    labels = await complete(client, path, text2, end)
    assert set(labels) == {f"C{i}" for i in range(1, 13)}
    # actions after 'transition', sorts after 'var x :'
    text3 = PAPER.read_text() + "\nvar other : "
    docs.change(path, text3)
    end = T.Position(text3.count("\n"), len(text3.rsplit("\n", 1)[1]))
    assert await complete(client, path, text3, end) == ["cell"]
    text4 = PAPER.read_text() + "\nup may cause robot_loc = "
    docs.change(path, text4)
    end = T.Position(text4.count("\n"), len(text4.rsplit("\n", 1)[1]))
    assert set(await complete(client, path, text4, end)) == {f"C{i}" for i in range(1, 13)}
    docs.close(path)


async def test_document_symbols(client, opened):
    syms = await client.text_document_document_symbol_async(T.DocumentSymbolParams(text_document=td(NAV)))
    names = [s.name for s in syms]
    assert names[0] == "navigation"
    for n in ("p_move", "sigma", "cell", "robot_loc", "obs robot_loc", "up", "right", "go_up",
              "has_right", "transition up", "observation up, down, left, right"):
        assert n in names, n
    go_up = next(s for s in syms if s.name == "go_up")
    assert go_up.kind == T.SymbolKind.Interface
    assert go_up.selection_range.start.line == line_of(NAV, "relation go_up(")
    world = await client.text_document_document_symbol_async(T.DocumentSymbolParams(text_document=td(PAPER)))
    values = next(s for s in world if s.name == "values cell")
    assert [c.name for c in values.children] == ["C1..C12"]
    assert [s.name for s in world] == ["paper12", "navigation", "values cell", "abstract",
                                       "pairs is_above", "pairs is_at_right", "pairs is_in"]


async def test_hover_on_a_cell_gives_its_hierarchy_path_and_neighbours(client, opened):
    text = await hover(client, PAPER, "(C12, S6)")
    assert "hierarchy of `robot_loc` (by `is_in`): `C12` in `S6` in `R3` in `B2`" in text
    # both directions of each grid relation: C10 is above C12, C12 is right of C11
    assert "- `is_above`: `(C10, C12)`\n" in text
    assert "- `is_at_right`: `(C12, C11)`\n" in text
    assert "is_in" not in text.split("neighbours", 1)[1]  # the hierarchy is not a neighbour
    c4 = await hover(client, PAPER, "(C4, C3)")
    assert "`C4` in `S2` in `R1` in `B1`" in c4
    assert "- `is_above`: `(C2, C4)`\n" in c4 and "- `is_at_right`: `(C4, C3)`, `(C7, C4)`\n" in c4
    section = await hover(client, PAPER, "(S6, R3)")
    assert "`S6` in `R3` in `B2`; holds `C11`, `C12`" in section
    assert "neighbours" not in section  # abstract values are in no grid pairs
    top = await hover(client, PAPER, "(R3, B2)", offset=len("(R3, B"))
    assert "hierarchy of `robot_loc` (by `is_in`): `B2`; holds `R3`" in top


async def test_hover_on_a_cell_of_a_hierarchy_that_rules_derive(client, tmp_path):
    """No pairs give the hierarchy: the path comes from the grounded world, as the compiler
    sees it."""
    carry = (ROOT / "examples" / "carry.kh").read_text()
    line = next(x for x in carry.splitlines() if x.startswith("pairs part_of"))
    path = tmp_path / "derived.kh"
    path.write_text(carry.replace(line, "part_of(X, West) :- cell(X), X != C3.\n"
                                        "part_of(C3, East)."))
    docs = Docs(client)
    docs.open(path)
    report = await docs.pull(path)
    assert not [d for d in report.items if d.severity == T.DiagnosticSeverity.Error]
    c2 = await hover(client, path, "(C2, C3)", offset=1)
    assert "hierarchy of `robot_loc` (by `part_of`): `C2` in `West`" in c2
    assert "- `step_right`: `(C1, C2)`, `(C2, C3)`" in c2
    east = await hover(client, path, "abstract West, East", offset=len("abstract West, E"))
    assert "`East`; holds `C3`" in east
    docs.close(path)
