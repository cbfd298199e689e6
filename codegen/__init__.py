"""Code generation: symbolic results -> C text ({filename: text}), and writing it."""
