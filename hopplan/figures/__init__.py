"""Figures for people: the hop's figures (hop), a sweep's (sweep), animations (animate), a diagnosis's (diagnosis)."""
