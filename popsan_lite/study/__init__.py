"""The study layer: the paper's comparisons and analyses (DNN-to-SNN conversion, encoder
separation, receptive fields), the reproduction report and the benchmarks. Paper Sec. 3."""
