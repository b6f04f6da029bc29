"""The monoobs web app: accounts, projects, videos, per-annotator cell labels."""
