"""Readable reports: HTML pages with tables and PNG figures, and terminal tables."""

from foodvision.report.html import HtmlReport, error_stats_table

__all__ = ["HtmlReport", "error_stats_table"]
