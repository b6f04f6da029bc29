"""The videos domain: routes (HTTP), service (plain functions), schemas."""
