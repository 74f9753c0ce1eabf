"""The limbs' appearance: patches, eigen-templates and the limb energies (eqs. 10-11)."""
