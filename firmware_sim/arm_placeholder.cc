// Removed once the arm sources exist.
