"""Reports: training curves (CSV/PNG); later the paper's tables and figures."""

from asgard.report.curves import Curve, load_curve, plateau, plot_curves, timesteps_to_fraction, write_curve_csv

__all__ = ["Curve", "load_curve", "plateau", "plot_curves", "timesteps_to_fraction", "write_curve_csv"]
