"""Wire messages, codec, validation and key expressions shared by stations, dashboard and CLI."""
