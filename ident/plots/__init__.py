"""Plots of ident's data objects (matplotlib, Agg backend).  Each ``*_plot`` returns the Figure."""

import matplotlib

matplotlib.use("Agg")
