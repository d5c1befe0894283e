"""Post-processing of run directories: fields, wavefronts, spectral verification."""
