"""pytest configuration shared by test/ (helpers live in the package test/support/)."""
