"""The Viser dashboard process."""
