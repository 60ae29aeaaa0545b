"""Analysis: measurements of what each shortcut of the seed costs."""
