"""The model layer: spiking neurons, BPTT, population coding and the networks (imports torch and
numpy only). Paper Sec. 2.2-2.3, Algorithm 1, supplementary Sec. 1."""
