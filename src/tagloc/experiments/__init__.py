"""The dissertation's experiments (chapter 6) and their extensions: scenarios, metrics, reports."""
