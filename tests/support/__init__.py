"""Test support: harnesses that start real stations, and fakes of what the project talks to."""
