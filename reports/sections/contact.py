"""Report section: contact states (Figs. 5-10), Fig. 11 and quasi-static insertion."""

from __future__ import annotations

import math
from dataclasses import dataclass

import linmodel
from design.contact.geometry import InsertionGeometry, paper_geometry
from design.contact.montecarlo import LocationStudy, location_error_study
from design.contact.planner import InsertionStudy, insertion_study
from design.contact.states import ContactState

from .. import paper
from ..commands.contact import DEFAULT_RUNS, DEFAULT_TRIALS
from ..figures import png_data_uri
from ..figures.contact import contact_states_figure, fig11_figure
from ..templating import render as _render

ORDER = 70
TITLE = "Contact-state estimation and insertion (Eqs. 21-25, Figs. 5-11)"

REPORT_TRIALS = 60   # per noise level; `ddc contact` runs DEFAULT_TRIALS
REPORT_RUNS = 3      # insertion runs per planner; `ddc contact` runs DEFAULT_RUNS
QUICK_TRIALS, QUICK_RUNS = 20, 2     # ``ddc report --quick``
#: Normal force of the Monte Carlo trials [N]; largest initial tilt of the insertion runs [rad].
FORCE_RANGE = (5.0, 20.0)
MAX_TILT = math.radians(3.0)

#: (state, variant, tilt [rad], parameter) of each drawn state.
EXAMPLES = (
    (ContactState.NONE, "", 0.0, 0.5),
    (ContactState.EDGE_ON_END, "MR", 0.06, 0.55),
    (ContactState.EDGE_ON_SIDE, "MR", -0.12, 0.5),
    (ContactState.CORNER_ON_SITE, "BL@top_left", 0.06, 0.985),
    (ContactState.BRIDGING, "left", math.radians(40), 0.0),
    (ContactState.CORNER_AND_EDGE, "left", -0.1, 0.0),
)


@dataclass(frozen=True)
class ContactSection:
    """Fig. 11's study and the insertion study of both planners, on the paper's geometry."""

    geometry: InsertionGeometry
    fig11: LocationStudy
    insertions: tuple[InsertionStudy, ...]     # least resistance, blind
    trials: int
    runs: int
    cli_trials: int
    cli_runs: int
    force_range_n: tuple[float, float]
    max_tilt_rad: float
    insertion_paper: dict


def compute(robot: linmodel.Robot | None = None, quick: bool = False) -> ContactSection:
    """The contact studies (on the paper's insertion geometry: ``robot`` does not enter);
    ``quick``: ``QUICK_TRIALS`` trials per level and ``QUICK_RUNS`` runs per planner."""
    geom = paper_geometry()
    trials, runs = (QUICK_TRIALS, QUICK_RUNS) if quick else (REPORT_TRIALS, REPORT_RUNS)
    st = location_error_study(geom, trials=trials, force_range=FORCE_RANGE)
    studies = tuple(insertion_study(geom, runs=runs, max_tilt=MAX_TILT, planner=p)
                    for p in ("least_resistance", "blind"))
    return ContactSection(geometry=geom, fig11=st, insertions=studies, trials=trials, runs=runs,
                          cli_trials=DEFAULT_TRIALS, cli_runs=DEFAULT_RUNS, force_range_n=FORCE_RANGE,
                          max_tilt_rad=MAX_TILT, insertion_paper=dict(paper.INSERTION))


def render(result: ContactSection) -> str:
    return _render("contact.html.j2", r=result, g=result.geometry, st=result.fig11, p=result.insertion_paper,
                   states_png=png_data_uri(contact_states_figure(result.geometry, EXAMPLES)),
                   fig11_png=png_data_uri(fig11_figure(result.fig11)))
