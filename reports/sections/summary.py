"""Report section: the headline results, ours beside the paper's, gathered from the other sections.

Computed last, from the other sections' results (passed explicitly), shown first. A result whose
section is absent is left out, never invented.
"""

from __future__ import annotations

from dataclasses import dataclass

from .. import paper
from ..templating import render as _render
from .certify import CertifySection
from .contact import ContactSection
from .cooperative import CooperativeSection
from .linear import LinearSection
from .table2 import Table2Section
from .zmp import ZmpSection

ORDER = 1
TITLE = "Summary of results"

#: The frequencies of the headline rows [Hz].
HEADLINE_HZ = (0.5, 1.0)


@dataclass(frozen=True)
class SuppressionRow:
    """DDC's suppression of the vehicle-frame error from theta_v, linear model."""

    frequency_hz: float
    x: float
    y: float


@dataclass(frozen=True)
class Table2Headline:
    """One Table 2 row, ours [mm] beside the paper's (None: the paper's "sensor resolution")."""

    frequency_hz: float
    ours: dict          # Table2Result.to_dict()'s row
    paper: dict         # paper.TABLE2's row


@dataclass(frozen=True)
class SummarySection:
    suppression: tuple[SuppressionRow, ...]
    table2: tuple[Table2Headline, ...]
    certify: CertifySection | None
    zmp: dict | None                    # ``ddc zmp --json``'s structure
    contact: ContactSection | None
    cooperative: dict | None            # ``InsertionComparison.summary()``
    paper_range: tuple[float, float]
    insertion_paper: dict
    is_paper_robot: bool = True         # the paper's column is shown for the paper's robot only
    cooperative_not_applicable: str = ""

    @property
    def empty(self) -> bool:
        return not (self.suppression or self.table2 or self.certify or self.zmp or self.contact
                    or self.cooperative or self.cooperative_not_applicable)


def _suppression(linear: LinearSection | None) -> tuple[SuppressionRow, ...]:
    if linear is None:
        return ()
    b = linear.bode
    return tuple(SuppressionRow(f, float(b.suppression("x_err_vehicle", "theta_v")[k]),
                                float(b.suppression("y_err_vehicle", "theta_v")[k]))
                 for f in HEADLINE_HZ if f in b.requested_hz for k in (b.marked[b.requested_hz.index(f)],))


def _table2(table2: Table2Section | None) -> tuple[Table2Headline, ...]:
    if table2 is None:
        return ()
    rows = []
    for r in table2.table2.to_dict()["rows"]:
        ref = paper.table2_row(r["frequency_hz"])
        if r["frequency_hz"] in HEADLINE_HZ and ref is not None:
            rows.append(Table2Headline(r["frequency_hz"], r, ref))
    return tuple(rows)


def compute(linear: LinearSection | None = None, table2: Table2Section | None = None,
            certify: CertifySection | None = None, zmp: ZmpSection | None = None,
            contact: ContactSection | None = None, cooperative: CooperativeSection | None = None) -> SummarySection:
    coop = cooperative.runs.summary() if cooperative is not None and cooperative.runs is not None else None
    firsts = [s for s in (linear, table2, certify, zmp, cooperative) if s is not None]
    is_paper = all(s.is_paper_robot for s in firsts)
    return SummarySection(suppression=_suppression(linear), table2=_table2(table2), certify=certify,
                          zmp=zmp.summary if zmp is not None else None, contact=contact, cooperative=coop,
                          paper_range=paper.table2_reduction_range(HEADLINE_HZ), insertion_paper=dict(paper.INSERTION),
                          is_paper_robot=is_paper,
                          cooperative_not_applicable=cooperative.not_applicable if cooperative is not None else "")


def render(result: SummarySection) -> str:
    return _render("summary.html.j2", r=result, p=result.insertion_paper)
