"""Shared builders for the tests: no tests live here (paths, the GCS link, fakes, fuzz budgets)."""
