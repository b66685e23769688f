"""The paper's claims under its stated settings and under the diagnosis's chosen ones, side by side.

``table1`` runs the paper's stated settings, ``table1_chosen`` the settings the
diagnosis chose on its tuning seeds (``conf/setting/chosen.yaml``); both report on
the held-out seeds 0-19. Each study's ``claims.md`` is made by the same rules
(:func:`pipelines.paper_results.claims`); this module sets the two verdicts of each
claim in one table, ``claims_stated_vs_chosen.md``, and adds to each Table 1 folder
its fixed-state detection (``detection.md``) and behaviour shifts (``behaviour.md``).
"""

from __future__ import annotations

from pathlib import Path

COLUMNS = ("claim", "paper", "ours", "seeds", "passes when", "verdict")


def parse_claims(path: Path) -> dict[str, dict[str, str]]:
    """The rows of a ``claims.md`` table, by claim."""
    rows = {}
    for line in path.read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split(" | ")]
        if not line.startswith("| ") or len(cells) != len(COLUMNS) or cells[0] == "claim":
            continue
        rows[cells[0]] = dict(zip(COLUMNS, cells, strict=True))
    return rows


def write_side_by_side(stated: Path, chosen: Path, out: Path, departures: list[str]) -> None:
    """``out``: each claim's rule, and what the stated and the chosen settings give, by the same rule."""
    a, b = parse_claims(stated), parse_claims(chosen)
    lines = ["# The paper's claims: stated settings against chosen settings", "",
             f"Stated: `{stated.parent.name or 'results'}/claims.md` (study `table1`); chosen: "
             f"`{chosen.parent.name}/claims.md` (study `table1_chosen`, settings chosen on the tuning seeds "
             "100-104 of the diagnosis studies only). The same rule decides both verdicts.", "",
             "Departures of the chosen settings from the paper, each with the evidence for it:", "",
             *[f"- {d}" for d in departures], "",
             "| claim | paper | passes when | stated: ours | seeds | verdict | chosen: ours | seeds | verdict |",
             "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for claim in [*a, *(c for c in b if c not in a)]:
        sa, sb = a.get(claim, {}), b.get(claim, {})
        base = sa or sb
        lines.append(f"| {claim} | {base['paper']} | {base['passes when']} | {sa.get('ours', 'not run')} | "
                     f"{sa.get('seeds', '')} | {sa.get('verdict', '')} | {sb.get('ours', 'not run')} | "
                     f"{sb.get('seeds', '')} | {sb.get('verdict', '')} |")  # fmt: skip
    passed = [sum(r.get("verdict") == "PASS" for r in rows.values()) for rows in (a, b)]
    lines += ["", f"PASS: stated {passed[0]} of {len(a)}, chosen {passed[1]} of {len(b)}."]
    out.write_text("\n".join(lines) + "\n")


def departures(setting: Path) -> list[str]:
    """The lines of a setting file's header that name a departure (``departure: ...``)."""
    found = []
    for line in setting.read_text().splitlines():
        text = line.lstrip("# ").strip()
        if line.startswith("#") and text.lower().startswith("departure:"):
            found.append(text.split(":", 1)[1].strip())
    return found
