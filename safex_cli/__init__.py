"""safex: safe exploration using demonstrations."""
