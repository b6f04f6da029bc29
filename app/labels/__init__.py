"""The labels domain: routes (HTTP), service (plain functions), schemas."""
