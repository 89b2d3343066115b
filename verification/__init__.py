"""corridornav.verification - evidence: runs proofs, rigorous checks and campaigns into reports.

Layer 4 (imports analysis, design and sim).
"""

from .verify import Report, verify

__all__ = ["Report", "verify"]
