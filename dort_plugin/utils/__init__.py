"""Small helpers shared by several packages (file I/O)."""
