

def test_kernels_cached_reads_numbas_index(monkeypatch):
    """The main job says it is compiling when the pruned kernel's cache is stale or absent."""
    from splitsearch.dp import prune

    assert isinstance(prune.kernels_cached(), bool)
    monkeypatch.setattr(prune.grouped_step._cache._cache_file, "_load_index", lambda: {})
    assert prune.kernels_cached() is False
    monkeypatch.setattr(prune.grouped_step._cache._cache_file, "_load_index", lambda: {("sig",): "entry"})
    assert prune.kernels_cached() is True
