# Inventory of the claims the three papers make, for the scorecard page.
# Each entry: the paper (its number: 001, 002 or 004), where the claim is,
# what the paper says or reports, and a regular expression that the `item` of
# a claim recorded by a notebook (dynlcd.scorecard.claim) must match for the
# claim to count as measured. The numbers here are the papers'; ours come only
# from executed notebooks.

- {paper: "001", item: "Eq. 1, L2 normalisation", paper_value: "f / (||f|| + c)", match: "^Eq\\. 1\\b"}
- {paper: "001", item: "Eq. 2, cross-path consistency", paper_value: "S1 = (1 - U) / 2", match: "^Eq\\. 2\\b"}
- {paper: "001", item: "Eq. 3-5, BEV grid-cell persistence", paper_value: "S2 = 1 - H / M with forgetting", match: "^Eq\\. 3"}
- {paper: "001", item: "Eq. 6, rank-ECDF", paper_value: "(rank + 1) / N", match: "^Eq\\. 6"}
- {paper: "001", item: "Eq. 7, EMA", paper_value: "gamma = 0.9", match: "^Eq\\. 7"}
- {paper: "001", item: "Eq. 8-10, Beta-Bernoulli fusion", paper_value: "q = alpha / (alpha + beta)", match: "^Eq\\. 8"}
- {paper: "001", item: "Sec. 2.3, soft weights before NetVLAD", paper_value: "w = 1 - q scales descriptors", match: "soft weight"}
- {paper: "001", item: "Sec. 2.4, geometric verification", paper_value: "2-D rigid RANSAC on BEV keypoints", match: "RANSAC"}
- {paper: "001", item: "Table 2, M2DP on KITTI-360", paper_value: "reported (table image)", match: "^Table 2.*M2DP"}
- {paper: "001", item: "Table 2, Scan Context on KITTI-360", paper_value: "reported (table image)", match: "^Table 2.*Scan ?Context"}
- {paper: "001", item: "Table 2, OverlapTransformer on KITTI-360", paper_value: "reported (table image)", match: "^Table 2.*OverlapTransformer"}
- {paper: "001", item: "Table 2, FUSIONLCD on KITTI-360", paper_value: "reported (table image)", match: "^Table 2.*FUSIONLCD"}
- {paper: "001", item: "Table 2, the proposed method best in AP, R@100 and F1", paper_value: "best on all three", match: "^Table 2.*(ours|proposed|fused|suppression)"}
- {paper: "001", item: "Table 3, baseline AP (KITTI-360-00)", paper_value: "0.895", match: "^Table 3, baseline, AP"}
- {paper: "001", item: "Table 3, fused AP (KITTI-360-00)", paper_value: "0.945", match: "^Table 3, fused, AP"}
- {paper: "001", item: "Table 3, a single cue raises precision and loses some recall", paper_value: "both single cues", match: "^Table 3, (cross-path|persistence) only"}
- {paper: "001", item: "Fig. 6, F1 improvement", paper_value: "F1 improves on every sequence", match: "^Fig\\. 6"}
- {paper: "001", item: "Fig. 7, stronger dynamics give larger gains", paper_value: "gain grows with the dynamic ratio", match: "^Fig\\. 7"}
- {paper: "001", item: "Fig. 8, PR curves of the ablation", paper_value: "fused steadier at mid-to-high recall", match: "^Fig\\. 8"}
- {paper: "001", item: "Sec. 3.2, headroom on KITTI-360-09", paper_value: "96.8 % baseline, +1.5 %", match: "headroom"}

- {paper: "002", item: "Eq. 8 and Algorithm 1 reach the global optimum", paper_value: "global optimum", match: "Algorithm 1"}
- {paper: "002", item: "Theorem 1, monotone decrease", paper_value: "objective decreases every iteration", match: "^Theorem 1"}
- {paper: "002", item: "Table II, St Lucia, SeqSLAM", paper_value: "32.25 %", match: "^Table II, St Lucia.*SeqSLAM"}
- {paper: "002", item: "Table II, St Lucia, ROMS l2,1 only", paper_value: "31.81 %", match: "^Table II, St Lucia.*l2,1 only"}
- {paper: "002", item: "Table II, St Lucia, ROMS G1 only", paper_value: "52.55 %", match: "^Table II, St Lucia.*G1 only"}
- {paper: "002", item: "Table II, St Lucia, ROMS", paper_value: "65.31 %", match: "^Table II, St Lucia.*ROMS \\(full\\)"}
- {paper: "002", item: "Table II, CMU-VL, SeqSLAM", paper_value: "12.83 %", match: "^Table II, CMU-VL.*SeqSLAM"}
- {paper: "002", item: "Table II, CMU-VL, ROMS l2,1 only", paper_value: "2.54 %", match: "^Table II, CMU-VL.*l2,1 only"}
- {paper: "002", item: "Table II, CMU-VL, ROMS G1 only", paper_value: "50.17 %", match: "^Table II, CMU-VL.*G1 only"}
- {paper: "002", item: "Table II, CMU-VL, ROMS", paper_value: "66.47 %", match: "^Table II, CMU-VL.*ROMS \\(full\\)"}
- {paper: "002", item: "Table II, Nordland, SeqSLAM", paper_value: "16.26 %", match: "^Table II, Nordland.*SeqSLAM"}
- {paper: "002", item: "Table II, Nordland, ROMS l2,1 only", paper_value: "4.83 %", match: "^Table II, Nordland.*l2,1 only"}
- {paper: "002", item: "Table II, Nordland, ROMS G1 only", paper_value: "36.92 %", match: "^Table II, Nordland.*G1 only"}
- {paper: "002", item: "Table II, Nordland, ROMS", paper_value: "57.36 %", match: "^Table II, Nordland.*ROMS \\(full\\)"}
- {paper: "002", item: "Table II caption, single-image matching has ~0 recall", paper_value: "about 0 %", match: "single-image"}
- {paper: "002", item: "Table II caption, single-image ~0 recall, measured with BRIEF-GIST and FAB-MAP", paper_value: "about 0 %", match: "^Table II caption, single-image.*(BRIEF-GIST|FAB-MAP)"}
- {paper: "002", item: "Fig. 5a, both regularisers needed", paper_value: "best with lam1, lam2 > 0", match: "^Fig\\. 5a"}
- {paper: "002", item: "Fig. 5b, longer sequences perform better", paper_value: "better with longer s", match: "^Fig\\. 5b"}
- {paper: "002", item: "Fig. 5c, overlap barely matters", paper_value: "almost identical", match: "^Fig\\. 5c"}
- {paper: "002", item: "Fig. 5d, global features beat local ORB; the ensemble is best", paper_value: "multimodal best", match: "^Fig\\. 5d"}

- {paper: "004", item: "Eq. 2, det(H) with box filters", paper_value: "Dxx Dyy - (0.9 Dxy)^2", match: "^Eq\\. 2"}
- {paper: "004", item: "Eq. 3, discrete Bayes filter", paper_value: "RTAB-Map's filter", match: "^Eq\\. 3"}
- {paper: "004", item: "Sec. 3.2, rotation-invariant SURF orientation", paper_value: "orientation from Haar responses", match: "orientation"}
- {paper: "004", item: "Table I, Lip6 Indoor, salient points", paper_value: "23.47 %", match: "^Table I, L6I, salient"}
- {paper: "004", item: "Table I, Lip6 Indoor, fixed partitioning", paper_value: "24.25 %", match: "^Table I, L6I, fixed"}
- {paper: "004", item: "Table I, New College, salient points", paper_value: "59.17 %", match: "^Table I, NC, salient"}
- {paper: "004", item: "Table I, New College, fixed partitioning", paper_value: "69.07 %", match: "^Table I, NC, fixed"}
- {paper: "004", item: "Table I, City Centre, salient points", paper_value: "95.75 %", match: "^Table I, CiC, salient"}
- {paper: "004", item: "Table I, City Centre, fixed partitioning", paper_value: "91.85 %", match: "^Table I, CiC, fixed"}
- {paper: "004", item: "Sec. 4, the heuristic finds 20 x 20 partitions best", paper_value: "20 x 20", match: "20 x 20"}
- {paper: "004", item: "Table I, Lip6 Indoor, fixed partitioning ahead of salient points", paper_value: "24.25 > 23.47", match: "^Table I, L6I: fixed partitioning beats"}
- {paper: "004", item: "Sec. 3.3, RTAB-Map's likelihood", paper_value: "RTAB-Map's adjustLikelihood (ref. [13])", match: "RTAB-Map likelihood"}
- {paper: "004", item: "Sec. 3.1, STM / WM / LTM memory management", paper_value: "STM FIFO, WM searched, LTM holds the rest", match: "^Sec\\. 3\\.1"}
- {paper: "004", item: "Sec. 3.2, SURF is fast", paper_value: "faster than SIFT (Bay et al.)", match: "fast way"}
