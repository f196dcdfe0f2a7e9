"""The reproduction of the dissertation: its reported values, the spec rows, the cases, the verdict
rules, the runner and the report."""
