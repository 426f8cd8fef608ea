"""The dataset on disk (the official FloNa layout), expert episodes, generation, validation, loading."""
