"""The demo project of ``monoobs serve --demo``."""
