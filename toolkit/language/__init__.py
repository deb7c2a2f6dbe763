"""Instructions: templates, referring expressions, names, ambiguity labels."""
