"""The users domain: routes (HTTP), service (plain functions), schemas."""
