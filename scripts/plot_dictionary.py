"""Rule plot_dictionary: the Fig. 7-style overview of a dictionary subset."""

from stepedge.dictionary import open_dictionary
from stepedge.plots import save_figure, figure_dictionary_subset
from stepedge.workflow import run_logged

run_logged(snakemake, lambda: save_figure(  # noqa: F821
    figure_dictionary_subset(open_dictionary(snakemake.input.store)), snakemake.output.figure))  # noqa: F821
