"""Generated C of ncsgs (never edited by hand): `ncsgs generate` writes this folder."""
