"""casl.drawing.figures: the paper's figure shows all of its title."""

from __future__ import annotations

import matplotlib.pyplot as plt
from matplotlib.text import Text

from casl.drawing.figures import fit_figure
from casl.simulation.scenarios import PaperScenario

TITLE = "CASL: learned safety value function h(x), paper scenario"  # casl paper's


def test_the_papers_title_is_neither_cut_nor_covered_by_a_colour_bar(paper_fit, paper_data):
    fig = fit_figure(
        paper_fit, paper_data, bounds=PaperScenario().bounds, title=TITLE, resolution=40
    )
    try:
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        (title,) = [t for t in fig.findobj(Text) if t.get_text() == TITLE]
        box = title.get_window_extent(renderer)
        assert fig.bbox.x0 <= box.x0 and box.x1 <= fig.bbox.x1 and box.y1 <= fig.bbox.y1
        for ax in fig.axes:  # the plot and both colour bars
            assert not box.overlaps(ax.get_window_extent(renderer)), ax
    finally:
        plt.close(fig)
