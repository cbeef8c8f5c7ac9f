"""Figures (matplotlib, Agg backend). Called from the CLI and examples only; nothing here reads data."""
