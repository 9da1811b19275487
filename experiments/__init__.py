"""Command-line experiments: episodes, the headline protocol, sweeps, reports."""
