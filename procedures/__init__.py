"""Procedure and bench files, the run engine, and the SQLite session store."""
