"""The demo report: self-contained HTML and summary.json."""

from .html import render_report, write_report

__all__ = ["render_report", "write_report"]
