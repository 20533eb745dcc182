"""Command-line tools around the DOS environments (dashboards)."""
