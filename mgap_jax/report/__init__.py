"""Reports: figures and Markdown drawn from results their callers pass."""
