"""Task loops built on the perception pipeline and the arm."""
