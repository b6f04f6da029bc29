"""The exports domain: routes (HTTP), service (plain functions), schemas."""
