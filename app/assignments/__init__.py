"""The assignments domain: routes (HTTP), service (plain functions), schemas."""
