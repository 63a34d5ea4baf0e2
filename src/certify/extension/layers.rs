//! C5's layer search: layer 0 (which parts of each cell lie in `D`), the frontier of each layer,
//! the growth of the frontier cells, the staged refinement, and the loop with its budgets (time,
//! layers, tree nodes). Guarantee: layers are computed synchronously over a frozen grid, cells in
//! a fixed order, so the result is identical for any thread count; a budget ends the search with
//! every layer proved so far.

use super::*;

impl ExtensionProblem<'_> {
    /// Layer 0: which parts of a cell lie in `D` (bisected where the cell straddles `D`'s
    /// boundary, down to the refinement depth).
    pub(super) fn classify(&self, b: &[Interval], depth: usize, max: usize) -> Sub {
        // The centre tells which proof can succeed: a box with its centre in D cannot be
        // outside D, one with its centre outside cannot be inside (f64 hints; the proofs are
        // the interval tests).
        let c: Vec<f64> = b.iter().map(|x| x.mid()).collect();
        let centre_in = self.centre_in_d(&c);
        if centre_in && self.in_d(b) {
            return Sub::Leaf(CLeaf::in_d());
        }
        if !centre_in && self.outside_d(b) {
            return Sub::Leaf(CLeaf::unreached(true));
        }
        if depth >= max {
            return Sub::Leaf(CLeaf::none());
        }
        let Some(d) = self.split_dim(b) else {
            return Sub::Leaf(CLeaf::none());
        };
        let (l, h) = halves(b, d).expect("split_dim checked");
        let sl = self.classify(&l, depth + 1, max);
        let sh = self.classify(&h, depth + 1, max);
        if sl.is_none() && sh.is_none() {
            Sub::Leaf(CLeaf::unreached(sl.is_outside() && sh.is_outside()))
        } else {
            Sub::Split(d, Box::new(sl), Box::new(sh))
        }
    }

    /// Whether the image hull (over all inputs and holds, `hull`) meets a box that joined at
    /// layer `since` or later: otherwise a search of `b` now sees the same set as its failed
    /// search at `since` and fails again. (Testing each candidate's image `f(b, u)` instead
    /// prunes nothing more on the paper's 3-D system, measured, at several times the cost.)
    pub(super) fn fresh(&self, grid: &Grid, entry: &Memo, b: &[Interval], since: u32) -> bool {
        let Some(y) = entry.hull.get_or_init(|| self.hull(b)).as_ref() else {
            return true;
        };
        !grid.each_cell_meeting(y, |c| {
            grid.max_layer[c] < since
                || grid.leaves_meeting(c, y, since, |l, _| {
                    !(l.kind == LeafKind::Reach && l.layer >= since)
                })
        })
    }

    /// Every `none` leaf of cell `c` that may gain tries to join layer `k`; the new tree if
    /// anything joined.
    pub(super) fn grow_cell(
        &self,
        grid: &Grid,
        memo: &CentreMemo,
        c: usize,
        max: usize,
        k: u32,
        deadline: Option<Instant>,
    ) -> Option<Vec<CNode>> {
        if past(deadline) {
            return None;
        }
        let mut nodes = grid.cells[c].clone();
        let mut stack = vec![(0usize, grid.cell_box(c), 0usize)];
        let mut todo = Vec::new();
        while let Some((i, b, depth)) = stack.pop() {
            match &nodes[i] {
                CNode::Leaf(l) if l.kind == LeafKind::None => {
                    todo.push((i, b, depth, l.outside, l.tried))
                }
                CNode::Leaf(_) => {}
                CNode::Split { dim, lo, hi, .. } => {
                    let (bl, bh) = halves(&b, *dim).expect("valid split");
                    stack.push((*hi, bh, depth + 1));
                    stack.push((*lo, bl, depth + 1));
                }
            }
        }
        let mut gained = false;
        for (i, b, depth, outside, tried) in todo {
            let sub = self.join(grid, memo, &b, depth, max, k, outside, tried, deadline);
            // A failed search still records its layer (the next one prunes against it).
            gained |= sub.gained();
            graft(&mut nodes, i, sub);
        }
        if gained {
            stamp(&mut nodes);
        }
        (gained || searched_any(&grid.cells[c], &nodes)).then_some(nodes)
    }

    /// The start of a deeper stage: undecided boxes (neither in `D` nor proved outside it) are
    /// classified down to the new depth `max`, and every `none` box counts as never searched
    /// (its failed searches were at the old depth). Returns the cells to take as changed: all.
    pub(super) fn deepen(&self, grid: &mut Grid, max: usize) -> Vec<bool> {
        let cells: Vec<Vec<CNode>> = (0..grid.cells.len())
            .into_par_iter()
            .map(|c| {
                let mut nodes = grid.cells[c].clone();
                let mut stack = vec![(0usize, grid.cell_box(c), 0usize)];
                let mut todo = Vec::new();
                while let Some((i, b, depth)) = stack.pop() {
                    match &mut nodes[i] {
                        CNode::Leaf(l) if l.kind == LeafKind::None => {
                            l.tried = 0;
                            if !l.outside && depth < max {
                                todo.push((i, b, depth));
                            }
                        }
                        CNode::Leaf(_) => {}
                        CNode::Split { dim, lo, hi, .. } => {
                            let (bl, bh) = halves(&b, *dim).expect("valid split");
                            stack.push((*hi, bh, depth + 1));
                            stack.push((*lo, bl, depth + 1));
                        }
                    }
                }
                for (i, b, depth) in todo {
                    let sub = self.classify(&b, depth, max);
                    if sub.gained() {
                        graft(&mut nodes, i, sub);
                    }
                }
                nodes
            })
            .collect();
        grid.cells = cells;
        vec![true; grid.cells.len()]
    }

    /// Run the extension: layer 0 (`in_d`), then layers until nothing joins or a limit is hit.
    pub fn run(&self, progress: Option<&indicatif::ProgressBar>) -> ExtensionResult {
        let t0 = Instant::now();
        // Checked per chunk of layer 0, per cell and per box of every layer, so the extension
        // ends on its share of the run's budget even when one layer would take minutes.
        let deadline = self.time_limit.map(|t| t0 + t);
        let n = self.n();
        let mut depths = self
            .stages
            .iter()
            .copied()
            .filter(|&r| r < self.refine)
            .chain([self.refine])
            .map(|r| r * n);
        let mut max = depths.next().expect("at least the final depth");
        let w = &self.window;
        let breaks: Vec<Vec<f64>> = self
            .sys
            .domain
            .iter()
            .zip(&w.cells)
            .map(|(d, &(f, c))| breakpoints(d.lo, d.hi, w.base)[f..=f + c].to_vec())
            .collect();
        let per_dim: Vec<usize> = w.cells.iter().map(|c| c.1).collect();
        let total = per_dim.iter().product();
        let mut grid = Grid {
            n,
            per_dim,
            offset: w.cells.iter().map(|c| c.0).collect(),
            breaks,
            cells: vec![vec![CNode::Leaf(CLeaf::none())]; total],
            max_layer: vec![0; total],
        };
        // Layer 0, in fixed chunks of cells with the node budget checked after each (near ∂D a
        // cell classifies into up to 2^(refine·n) leaves: in 6-D layer 0 alone can outgrow the
        // budget). Cells past a cut stay one unsearched `none` leaf (claiming nothing) and the
        // extension stops after layer 0; the chunks do not depend on the thread count.
        const CHUNK: usize = 4096;
        let mut classified: Vec<Vec<CNode>> = Vec::with_capacity(total);
        let mut used = 0u64;
        let mut cut = false;
        let mut out_of_time = false;
        let beat = crate::progress::heartbeat("C5 layer 0");
        for start in (0..total).step_by(CHUNK) {
            let end = (start + CHUNK).min(total);
            if !cut && past(deadline) {
                cut = true;
                out_of_time = true;
            }
            if cut {
                classified.extend((start..end).map(|_| vec![CNode::Leaf(CLeaf::none())]));
                continue;
            }
            let part: Vec<Vec<CNode>> = (start..end)
                .into_par_iter()
                .map(|c| {
                    let mut nodes = vec![CNode::Leaf(CLeaf::none())];
                    graft(&mut nodes, 0, self.classify(&grid.cell_box(c), 0, max));
                    nodes
                })
                .collect();
            used += part.iter().map(|c| c.len() as u64).sum::<u64>();
            classified.extend(part);
            cut = used + (total - end) as u64 > self.max_nodes;
        }
        drop(beat);
        grid.cells = classified;
        let t_layer0 = t0.elapsed().as_secs_f64();
        if out_of_time {
            crate::progress::line(
                "C5: time limit reached in layer 0; the cells not classified claim nothing and no layer is searched",
            );
            return self.finish(grid, Vec::new(), "time limit (layer 0)".to_string(), t0);
        }
        if cut {
            crate::progress::line(&format!(
                "C5: memory budget reached in layer 0 ({used} tree nodes of {} allowed, {total} cells); no layer is searched",
                self.max_nodes
            ));
            let stop = "memory budget (layer 0)".to_string();
            return self.finish(grid, Vec::new(), stop, t0);
        }
        let mut changed: Vec<bool> = (0..total)
            .map(|c| {
                grid.cells[c]
                    .iter()
                    .any(|n| matches!(n, CNode::Leaf(l) if l.kind == LeafKind::InD))
            })
            .collect();
        // Which cells' one-step images (over all of U) can meet each cell: index ranges per
        // cell, not lists of pairs (in 6-D a cell's hull meets thousands of cells: the lists of
        // the PVTOL's 1.7 M-cell window filled 24 GB and the kernel killed the run, measured).
        // With the policy's held images a hull costs up to `policy_hold` closed-loop steps, so
        // over a large window this takes minutes: a heartbeat, and past the time limit the
        // unbounded hull (it only prunes the search, which then stops at once).
        let beat = crate::progress::heartbeat("C5 image hulls");
        let hulls = HullRanges::of(&grid, |c| {
            let everywhere = || vec![Interval::new(f64::NEG_INFINITY, f64::INFINITY); n];
            if past(deadline) {
                return everywhere();
            }
            self.hull(&grid.cell_box(c)).unwrap_or_else(everywhere)
        });
        drop(beat);
        let mut per_layer: Vec<u64> = Vec::new();
        let mut stop = String::from("no frontier box joined");
        // An eighth of the memory budget (the nodes take the rest).
        let scores = self.slots();
        // The key, the scores, the hull and the map's overhead.
        let entry = (8 * scores + 16 * n + 16 * n + 160) as u64;
        let memo = CentreMemo::new(
            self.max_nodes
                .saturating_mul(crate::settings::bytes_per_leaf(n))
                / 8
                / entry,
            scores,
        );
        let mut k = 1u32;
        while k as usize <= self.max_layers {
            if past(deadline) {
                stop = "time limit".into();
                crate::progress::line(&format!(
                    "C5: time limit reached before layer {k}; the layers proved so far are kept"
                ));
                break;
            }
            if grid.cells.iter().map(|c| c.len() as u64).sum::<u64>() > self.max_nodes {
                stop = "memory budget".into();
                crate::progress::line(&format!(
                    "C5: memory budget reached before layer {k}; the layers proved so far are kept"
                ));
                break;
            }
            // A layer can take minutes: a line every 10 s while it runs.
            let beat = crate::progress::heartbeat(&format!("C5 layer {k}"));
            let t_layer = Instant::now();
            let frontier: Vec<usize> = hulls
                .meeting(&grid.per_dim, &changed)
                .into_iter()
                .filter(|&c| grid.has_none(c))
                .collect();
            let results: Vec<(usize, Option<Vec<CNode>>)> = frontier
                .par_iter()
                .map(|&c| (c, self.grow_cell(&grid, &memo, c, max, k, deadline)))
                .collect();
            drop(beat);
            changed = vec![false; total];
            let mut joined = 0u64;
            for (c, nodes) in results {
                if let Some(nodes) = nodes {
                    let new = nodes
                        .iter()
                        .filter(|n| matches!(n, CNode::Leaf(l) if l.kind == LeafKind::Reach && l.layer == k))
                        .count() as u64;
                    grid.cells[c] = nodes;
                    if new > 0 {
                        joined += new;
                        changed[c] = true;
                        grid.max_layer[c] = k;
                    }
                }
            }
            if std::env::var_os("DOSVERIFY_DEBUG").is_some() {
                eprintln!(
                    "C5 layer {k}: {} frontier cells, {joined} joined, {:.2}s, joins {}, reaches {}",
                    frontier.len(),
                    t0.elapsed().as_secs_f64(),
                    JOINS.load(std::sync::atomic::Ordering::Relaxed),
                    REACHES.load(std::sync::atomic::Ordering::Relaxed)
                );
            }
            if past(deadline) {
                // The layer was cut: what joined is kept (each join is proved on its own).
                if joined > 0 {
                    per_layer.push(joined);
                }
                stop = "time limit".into();
                crate::progress::line(&format!(
                    "C5: time limit reached in layer {k}; {joined} boxes had joined it, the layers proved so far are kept"
                ));
                break;
            }
            // Nothing joined (or no frontier was left): the stage has converged; the next,
            // deeper one starts at the same layer, or the extension ends.
            if joined == 0 {
                match depths.next() {
                    Some(_) if past(deadline) => {
                        stop = "time limit".into();
                        break;
                    }
                    Some(d) => {
                        // Deepening re-classifies every undecided box and can take minutes.
                        if let Some(p) = progress {
                            let msg = format!(
                                "  C5: converged at refine {} after layer {}, {:.1} s; \
                                 going on at refine {}",
                                max / n,
                                k - 1,
                                t0.elapsed().as_secs_f64(),
                                d / n
                            );
                            p.suspend(|| crate::progress::line(&msg));
                        }
                        max = d;
                        changed = self.deepen(&mut grid, max);
                        continue;
                    }
                    None => break,
                }
            }
            per_layer.push(joined);
            if let Some(p) = progress {
                let msg = format!(
                    "C5 layer {k}: {} frontier cells, {joined} boxes joined",
                    frontier.len()
                );
                // Without a terminal the spinner is invisible: every tenth layer as a line, and
                // every layer that took seconds (in 4–6 states each takes minutes).
                let slow = t_layer.elapsed().as_secs_f64() >= 5.0;
                if (k % 10 == 1 || slow) && !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
                    crate::progress::line(&format!(
                        "  {msg}, {:.1} s (layer {:.1} s)",
                        t0.elapsed().as_secs_f64(),
                        t_layer.elapsed().as_secs_f64()
                    ));
                }
                p.set_message(msg);
                p.set_position(k as u64);
            }
            if k as usize == self.max_layers {
                stop = "layer limit".into();
            }
            k += 1;
        }
        if std::env::var_os("DOSVERIFY_DEBUG").is_some() {
            eprintln!(
                "C5: layer 0 {t_layer0:.2}s, total {:.2}s, joins {}, reaches {}",
                t0.elapsed().as_secs_f64(),
                JOINS.load(std::sync::atomic::Ordering::Relaxed),
                REACHES.load(std::sync::atomic::Ordering::Relaxed)
            );
        }
        self.finish(grid, per_layer, stop, t0)
    }
}
