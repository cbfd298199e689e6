"""The C generated for the default CE152 design (never edited by hand: `ncsgs generate --out
generated` rewrites every file here but this one, which makes the folder the package
``ncsgs.generated``)."""
