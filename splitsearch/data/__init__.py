"""Shipped data: ADVISOR 2003 drive cycles and component maps (see PROVENANCE.md, ADVISOR_NOTICE.txt)."""
