"""diffmas package."""
