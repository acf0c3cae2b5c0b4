"""ustar."""
