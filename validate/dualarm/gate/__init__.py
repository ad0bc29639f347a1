"""The gate: the checks and their severities, the budgets from measured floors, and the
suspects a failed check names."""
