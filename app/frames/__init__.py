"""The frames domain: routes (HTTP), service (plain functions), schemas."""
