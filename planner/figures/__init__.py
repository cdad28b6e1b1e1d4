"""Figures (matplotlib PNG, plotly HTML). Imported on demand; nothing here is needed by the planner."""
