"""Compliant vacuum suction cup: Dex-Net 3.0's seal and wrench-resistance model (Mahler et al., ICRA 2018)."""
