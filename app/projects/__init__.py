"""The projects domain: routes (HTTP), service (plain functions), schemas."""
