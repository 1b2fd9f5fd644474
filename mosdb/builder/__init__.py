"""``mosdb build``: named datasets from recipes (collection, curation, dataset cards and quality figures)."""
