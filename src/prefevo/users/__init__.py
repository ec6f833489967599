"""Users and what they teach: preferences, scores, surrogate users and user models."""
