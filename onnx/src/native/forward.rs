//! The world model's forward pass on plain slices: batched linear layers through
//! [`gemm::linear`], attention, layer norms and activations as loops over one row at a time.
//! The loops are generic over `FMA`: whether the copy being compiled fuses multiply-adds.
//!
//! The per-row context (history keys and values, the action's conditioning and every block's
//! adaLN shifts, scales and gates) depends only on what `set_context` is given, so it is
//! computed once per context and read by every MaskGIT step that follows.

use plan8_core::exp::exp;

use super::gemm::{self, madd};
use super::weights::{Linear, Weights};

/// Why a forward pass could not run (sizes that disagree, ids out of range).
pub(crate) type Fault = String;

/// `y[rows, out] = x[rows, in] W + b`.
#[inline(always)]
fn linear<const FMA: bool>(l: &Linear, x: &[f32], rows: usize, y: &mut [f32]) -> Result<(), Fault> {
    let (i, o) = (l.inputs, l.outputs);
    if x.len() < rows * i || y.len() < rows * o || l.b.len() != o {
        return Err(format!(
            "a {i} -> {o} layer on {rows} rows got {} inputs, {} outputs and {} biases",
            x.len(),
            y.len(),
            l.b.len()
        ));
    }
    gemm::linear::<FMA>(&l.packed, &l.b, x, rows, y);
    Ok(())
}

#[inline(always)]
fn silu(x: f32) -> f32 {
    x / (1.0 + exp(-x))
}

/// GELU, tanh approximation (PyTorch's `approximate="tanh"`).
#[inline(always)]
fn gelu_tanh(x: f32) -> f32 {
    const K: f32 = 0.797_884_6; // sqrt(2 / pi)
    let z = K * (x + 0.044_715 * x * x * x);
    // tanh(z) = 1 - 2 / (exp(2z) + 1): one exp, exact at both ends.
    x - x / (exp(2.0 * z) + 1.0)
}

/// The sum of `v`, accumulated in 8 lanes (a plain float sum is a serial chain the compiler
/// may not reorder).
#[inline(always)]
fn sum8(v: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let mut chunks = v.chunks_exact(8);
    for c in &mut chunks {
        for k in 0..8 {
            acc[k] += c[k];
        }
    }
    let mut total = 0.0;
    for x in chunks.remainder() {
        total += x;
    }
    (acc[0] + acc[4]) + (acc[1] + acc[5]) + (acc[2] + acc[6]) + (acc[3] + acc[7]) + total
}

/// [`gelu_tanh`] over a slice, 8 values at a time (a plain loop over the slice stayed scalar).
#[inline(always)]
fn gelu_all(v: &mut [f32]) {
    let mut chunks = v.chunks_exact_mut(8);
    for c in &mut chunks {
        let c: &mut [f32; 8] = match c.try_into() {
            Ok(c) => c,
            Err(_) => continue,
        };
        for x in c.iter_mut() {
            *x = gelu_tanh(*x);
        }
    }
    for x in chunks.into_remainder() {
        *x = gelu_tanh(*x);
    }
}

/// What `set_context` computes for a chunk of rows.
#[derive(Default)]
pub(crate) struct Context {
    pub(crate) rows: usize,
    /// The actions `c` and the adaLN vectors were computed from (empty: none yet).
    actions: Vec<[f32; 3]>,
    /// `[rows, d]`: conditioning after its SiLU.
    c: Vec<f32>,
    /// `[rows, d]`: scratch for the action MLP.
    t: Vec<f32>,
    /// Per block `[rows, 9 d]`.
    mods: Vec<Vec<f32>>,
    /// `[rows, 2 d]`.
    out_mod: Vec<f32>,
    /// `[rows, heads, d / heads, tau N]`: the history keys, transposed per row and head.
    hkt: Vec<f32>,
    /// `[rows, tau N, d]`: the history values.
    hv: Vec<f32>,
    /// `[d]`: one key before it is transposed.
    k_row: Vec<f32>,
    /// `[rows, tau N]`: the history id each slot's key and value were made from ([`NO_ID`]:
    /// none yet).
    ids: Vec<u32>,
}

/// A slot of [`Context::ids`] that holds no key yet (ids are at most `u16::MAX`).
const NO_ID: u32 = u32::MAX;

/// Activations of one predict call on a chunk.
#[derive(Default)]
pub(crate) struct Work {
    x: Vec<f32>,
    h: Vec<f32>,
    qkv: Vec<f32>,
    o: Vec<f32>,
    y: Vec<f32>,
    f: Vec<f32>,
    scores: Vec<f32>,
    /// `[d / heads, N]`: one row's and head's self-attention keys, transposed.
    kt: Vec<f32>,
    /// `[rows, k]`: the masked positions of each row, when only theirs are computed.
    sel: Vec<usize>,
    /// `[rows, k, width]`: their logits, before they are put in place.
    lc: Vec<f32>,
}

fn fit(v: &mut Vec<f32>, len: usize) {
    if v.len() != len {
        v.resize(len, 0.0);
    }
}

/// Fills `ctx` for `rows` rows from their history ids `[rows, tau N]` and actions `[rows, 3]`.
#[inline(always)]
fn set_context_body<const FMA: bool>(
    w: &Weights,
    history: &[u16],
    actions: &[[f32; 3]],
    ctx: &mut Context,
) -> Result<(), Fault> {
    let rows = actions.len();
    let t = w.history * w.tokens;
    if history.len() != rows * t {
        return Err(format!(
            "history has {} ids, {rows} rows need {}",
            history.len(),
            rows * t
        ));
    }
    if let Some(&bad) = history.iter().find(|&&id| usize::from(id) > w.mask_id) {
        return Err(format!(
            "history id {bad} is above the mask id {}",
            w.mask_id
        ));
    }
    ctx.rows = rows;
    // The action's part (conditioning and adaLN vectors) is kept while the actions repeat: the
    // MaskGIT steps of one frame redraw only the history's mask.
    let same =
        |a: &[f32; 3], b: &[f32; 3]| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
    let repeat =
        ctx.actions.len() == rows && ctx.actions.iter().zip(actions).all(|(a, b)| same(a, b));
    if !repeat {
        action_part::<FMA>(w, actions, ctx)?;
    }
    history_part(w, history, ctx);
    Ok(())
}

/// The conditioning `c` and every adaLN vector, from the actions.
#[inline(always)]
fn action_part<const FMA: bool>(
    w: &Weights,
    actions: &[[f32; 3]],
    ctx: &mut Context,
) -> Result<(), Fault> {
    let (d, rows) = (w.d, actions.len());
    ctx.actions.clear();
    fit(&mut ctx.c, rows * d);
    fit(&mut ctx.t, rows * d);
    // act1 on [rows, 3]: three multiply-adds per output, not worth a matrix product.
    for (r, a) in actions.iter().enumerate() {
        let out = &mut ctx.t[r * d..(r + 1) * d];
        out.copy_from_slice(&w.act1.b);
        for (k, &ak) in a.iter().enumerate() {
            for (o, &wk) in out.iter_mut().zip(&w.act1.w[k * d..(k + 1) * d]) {
                *o += ak * wk;
            }
        }
        out.iter_mut().for_each(|v| *v = silu(*v));
    }
    linear::<FMA>(&w.act2, &ctx.t, rows, &mut ctx.c)?;
    for row in ctx.c.chunks_exact_mut(d) {
        for (v, &tm) in row.iter_mut().zip(&w.time) {
            *v = silu(*v + tm);
        }
    }
    ctx.mods.resize_with(w.blocks.len(), Vec::new);
    for (b, m) in w.blocks.iter().zip(&mut ctx.mods) {
        fit(m, rows * 9 * d);
        linear::<FMA>(&b.ada, &ctx.c, rows, m)?;
    }
    fit(&mut ctx.out_mod, rows * 2 * d);
    linear::<FMA>(&w.ada_out, &ctx.c, rows, &mut ctx.out_mod)?;
    ctx.actions.extend_from_slice(actions);
    Ok(())
}

/// The history's keys (transposed per head) and values. A key and a value depend on their
/// position and id alone, so a slot that holds the id its vectors were made from keeps them:
/// the MaskGIT steps of one frame redraw only the history's mask, and a call after the first
/// recomputes at most the 2 ⌊ρN⌋ slots per frame whose mask moved (same values, bit for bit).
#[inline(always)]
fn history_part(w: &Weights, history: &[u16], ctx: &mut Context) {
    let (d, rows) = (w.d, ctx.rows);
    let t = w.history * w.tokens;
    if ctx.ids.len() != rows * t {
        ctx.ids.clear();
        ctx.ids.resize(rows * t, NO_ID);
    }
    fit(&mut ctx.hkt, rows * t * d);
    fit(&mut ctx.hv, rows * t * d);
    fit(&mut ctx.k_row, d);
    let dh = d / w.heads;
    for (r, ids) in history.chunks_exact(t).enumerate() {
        for (j, &id) in ids.iter().enumerate() {
            let slot = r * t + j;
            if ctx.ids[slot] == u32::from(id) {
                continue;
            }
            let k = &mut ctx.k_row[..d];
            w.hist_k
                .sum_into(usize::from(id), &w.pos_k[j * d..(j + 1) * d], k);
            w.hist_v.sum_into(
                usize::from(id),
                &w.pos_v[j * d..(j + 1) * d],
                &mut ctx.hv[slot * d..(slot + 1) * d],
            );
            for hh in 0..w.heads {
                let kt = &mut ctx.hkt[(r * w.heads + hh) * dh * t..(r * w.heads + hh + 1) * dh * t];
                for c in 0..dh {
                    kt[c * t + j] = k[hh * dh + c];
                }
            }
            ctx.ids[slot] = u32::from(id);
        }
    }
}

/// Where a row's adaLN shift and scale lie: each row's vectors are `stride` long in `mods`,
/// shift at `shift`, scale at `scale` (offsets within the row), `d` wide each.
#[derive(Clone, Copy)]
struct Modulation<'a> {
    mods: &'a [f32],
    stride: usize,
    shift: usize,
    scale: usize,
}

/// `h = LN(x) (1 + scale) + shift` for every token of every row (`tokens` tokens of `d`).
#[inline(always)]
fn norm_modulate(x: &[f32], h: &mut [f32], d: usize, tokens: usize, eps: f32, at: Modulation<'_>) {
    let Modulation {
        mods,
        stride,
        shift: shift_at,
        scale: scale_at,
    } = at;
    for (r, (xr, hr)) in x
        .chunks_exact(tokens * d)
        .zip(h.chunks_exact_mut(tokens * d))
        .enumerate()
    {
        let m = &mods[r * stride..(r + 1) * stride];
        let (shift, scale) = (&m[shift_at..shift_at + d], &m[scale_at..scale_at + d]);
        for (xi, hi) in xr.chunks_exact(d).zip(hr.chunks_exact_mut(d)) {
            let mean = sum8(xi) / d as f32;
            let mut sq = [0.0f32; 8];
            let mut chunks = xi.chunks_exact(8);
            for c in &mut chunks {
                for k in 0..8 {
                    sq[k] += (c[k] - mean) * (c[k] - mean);
                }
            }
            let tail: f32 = chunks
                .remainder()
                .iter()
                .map(|v| (v - mean) * (v - mean))
                .sum();
            let var = (sum8(&sq) + tail) / d as f32;
            let inv = 1.0 / (var + eps).sqrt();
            for (((o, &v), &s), &k) in hi.iter_mut().zip(xi).zip(shift).zip(scale) {
                *o = (v - mean) * inv * (1.0 + k) + s;
            }
        }
    }
}

/// `x += gate ⊙ y` per row; `gate` is the row's `[d]` slice of `mods` at `gate_at`.
#[inline(always)]
fn gated_add(
    x: &mut [f32],
    y: &[f32],
    d: usize,
    tokens: usize,
    mods: &[f32],
    stride: usize,
    gate_at: usize,
) {
    for (r, (xr, yr)) in x
        .chunks_exact_mut(tokens * d)
        .zip(y.chunks_exact(tokens * d))
        .enumerate()
    {
        let g = &mods[r * stride + gate_at..r * stride + gate_at + d];
        for (xi, yi) in xr.chunks_exact_mut(d).zip(yr.chunks_exact(d)) {
            for ((a, &b), &gg) in xi.iter_mut().zip(yi).zip(g) {
                *a += gg * b;
            }
        }
    }
}

/// Attention weights are `exp(clip(score, ±SCORE_CLIP))` over their sum, as in the export form
/// (`plan8_models.layers`, "exp-clip"): softmax exactly while every score lies within the clip.
const SCORE_CLIP: f32 = 60.0;

/// Softmax attention of one query `q` (`dh` wide) over `nk` keys stored transposed,
/// `kt[c * nk + j]` = component `c` of key `j`, and values at `v[j * vs ..][..dh]`; writes the
/// result to `o` (`dh` wide). The scores are accumulated over contiguous runs of keys
/// (`scores[..nk] += q[c] * kt[c]`), which the compiler vectorises; a dot product per key
/// would be a serial float reduction. The shapes plan8 ships (8 or 32 keys of 16) run
/// [`attend_fixed`], whose accumulators stay in registers.
#[inline(always)]
fn attend<const FMA: bool>(
    q: &[f32],
    kt: &[f32],
    v: &[f32],
    vs: usize,
    o: &mut [f32],
    nk: usize,
    scores: &mut [f32],
) {
    let dh = o.len();
    match (nk, dh) {
        (8, 16) => return attend_fixed::<8, 16, 4, 4, FMA>(q, kt, v, vs, o),
        (16, 16) => return attend_fixed::<16, 16, 2, 4, FMA>(q, kt, v, vs, o),
        (32, 16) => return attend_fixed::<32, 16, 2, 4, FMA>(q, kt, v, vs, o),
        (64, 16) => return attend_fixed::<64, 16, 1, 4, FMA>(q, kt, v, vs, o),
        _ => {}
    }
    let scale = 1.0 / (dh as f32).sqrt();
    let s = &mut scores[..nk];
    s.fill(0.0);
    for (c, &qc) in q[..dh].iter().enumerate() {
        let qc = qc * scale;
        for (sj, &k) in s.iter_mut().zip(&kt[c * nk..(c + 1) * nk]) {
            *sj = madd::<FMA>(qc, k, *sj);
        }
    }
    for sj in s.iter_mut() {
        *sj = exp(sj.clamp(-SCORE_CLIP, SCORE_CLIP));
    }
    let sum = sum8(s);
    o.fill(0.0);
    for (j, &sj) in s.iter().enumerate() {
        for (a, &b) in o.iter_mut().zip(&v[j * vs..j * vs + dh]) {
            *a = madd::<FMA>(sj, b, *a);
        }
    }
    let inv = 1.0 / sum;
    o.iter_mut().for_each(|a| *a *= inv);
}

/// [`attend`] for `NK` keys of `DH` components, known at compile time. The scores are summed
/// over the key components in `PS` interleaved partial sums and the values over the keys in
/// `PV`: one running sum per output would be a chain of dependent multiply-adds (16 or 32
/// long) that waits on the adder's latency instead of filling both of its ports.
#[inline(always)]
fn attend_fixed<
    const NK: usize,
    const DH: usize,
    const PS: usize,
    const PV: usize,
    const FMA: bool,
>(
    q: &[f32],
    kt: &[f32],
    v: &[f32],
    vs: usize,
    o: &mut [f32],
) {
    let scale = 1.0 / (DH as f32).sqrt();
    let mut part = [[0.0f32; NK]; PS];
    let kt = &kt[..NK * DH];
    for c0 in (0..DH).step_by(PS) {
        for (p, sp) in part.iter_mut().enumerate() {
            let c = c0 + p;
            if c < DH {
                let qc = q[c] * scale;
                let row = &kt[c * NK..(c + 1) * NK];
                for j in 0..NK {
                    sp[j] = madd::<FMA>(qc, row[j], sp[j]);
                }
            }
        }
    }
    let mut s = [0.0f32; NK];
    for j in 0..NK {
        let mut t = 0.0;
        for sp in &part {
            t += sp[j];
        }
        s[j] = exp(t.clamp(-SCORE_CLIP, SCORE_CLIP));
    }
    let sum = sum8(&s);
    let mut acc = [[0.0f32; DH]; PV];
    for j0 in (0..NK).step_by(PV) {
        for (p, ap) in acc.iter_mut().enumerate() {
            let j = j0 + p;
            if j < NK {
                let vj = &v[j * vs..j * vs + DH];
                for c in 0..DH {
                    ap[c] = madd::<FMA>(s[j], vj[c], ap[c]);
                }
            }
        }
    }
    let inv = 1.0 / sum;
    for c in 0..DH {
        let mut t = 0.0;
        for ap in &acc {
            t += ap[c];
        }
        o[c] = t * inv;
    }
}

/// Copies the keys of one row and head, `nk` of them at `k[j * ks + off ..][..dh]`, into
/// `kt` transposed (`kt[c * nk + j]`).
#[inline(always)]
fn transpose_keys(k: &[f32], ks: usize, off: usize, dh: usize, nk: usize, kt: &mut [f32]) {
    for j in 0..nk {
        for c in 0..dh {
            kt[c * nk + j] = k[j * ks + off + c];
        }
    }
}

/// How many targets of each row are the mask id, if every row has the same number.
fn masked_per_row(targets: &[u16], n: usize, mask: usize) -> Option<usize> {
    let mut rows = targets.chunks_exact(n.max(1));
    let count = |row: &[u16]| row.iter().filter(|&&t| usize::from(t) == mask).count();
    let k = count(rows.next()?);
    rows.all(|row| count(row) == k).then_some(k)
}

/// Moves the masked tokens' activations of every row (`[rows, N, d]` in `x`) to the front of
/// `x` as `[rows, k, d]`, in position order, and records their positions in `sel`. In place:
/// a token only ever moves towards the front.
fn keep_masked(
    x: &mut [f32],
    targets: &[u16],
    mask: usize,
    n: usize,
    d: usize,
    sel: &mut Vec<usize>,
) {
    sel.clear();
    let mut to = 0;
    for (r, row) in targets.chunks_exact(n).enumerate() {
        for (p, &t) in row.iter().enumerate() {
            if usize::from(t) == mask {
                let from = (r * n + p) * d;
                x.copy_within(from..from + d, to * d);
                sel.push(p);
                to += 1;
            }
        }
    }
}

/// Logits `[rows, N, width]` for target ids `[rows, N]` under `ctx`. With `masked_only`,
/// only the positions whose target is the mask id get theirs (the others are set to NaN)
/// when every row has the same number of them: after the last block's self-attention a token
/// no longer mixes with the others (cross-attention, the MLP and the head act on each token
/// alone), so the rest of that block and the head run on the masked tokens only. Their
/// logits are the ones the full pass computes, bit for bit: every output is the same sum.
#[inline(always)]
fn predict_body<const FMA: bool>(
    w: &Weights,
    ctx: &Context,
    targets: &[u16],
    logits: &mut [f32],
    work: &mut Work,
    masked_only: bool,
) -> Result<(), Fault> {
    let (d, n, rows) = (w.d, w.tokens, ctx.rows);
    let m = rows * n;
    let t = w.history * w.tokens;
    if targets.len() != m || logits.len() != m * w.width {
        return Err(format!(
            "targets/logits hold {}/{} values, {rows} rows need {m}/{}",
            targets.len(),
            logits.len(),
            m * w.width
        ));
    }
    if let Some(&bad) = targets.iter().find(|&&id| usize::from(id) > w.mask_id) {
        return Err(format!(
            "target id {bad} is above the mask id {}",
            w.mask_id
        ));
    }
    let hidden = w.blocks.first().map_or(0, |b| b.fc.outputs);
    fit(&mut work.x, m * d);
    fit(&mut work.h, m * d);
    fit(&mut work.qkv, m * 3 * d);
    fit(&mut work.o, m * d);
    fit(&mut work.y, m * d);
    fit(&mut work.f, m * hidden);
    fit(&mut work.scores, t.max(n));
    fit(&mut work.kt, d / w.heads * n);
    for (i, (&id, x)) in targets.iter().zip(work.x.chunks_exact_mut(d)).enumerate() {
        let p = i % n;
        x.copy_from_slice(&w.pos_tgt[p * d..(p + 1) * d]);
        w.embed.add_to(usize::from(id), x);
    }
    let dh = d / w.heads;
    let stride = 9 * d;
    // Tokens per row after the last block's self-attention (`k` when only the masked ones run).
    let keep = masked_only
        .then(|| masked_per_row(targets, n, w.mask_id))
        .flatten()
        .filter(|&k| k > 0 && k < n);
    let mut tn = n;
    let blocks = w.blocks.len();
    for (bi, (b, mods)) in w.blocks.iter().zip(&ctx.mods).enumerate() {
        // The block's 9 d adaLN values: (shift, scale, gate) for self-attention at 0, for
        // cross-attention at 3 d, for the MLP at 6 d.
        let at = |k: usize| Modulation {
            mods,
            stride,
            shift: k * d,
            scale: (k + 1) * d,
        };
        // Self-attention over the N targets.
        norm_modulate(&work.x, &mut work.h, d, n, w.eps, at(0));
        linear::<FMA>(&b.qkv, &work.h, m, &mut work.qkv)?;
        for r in 0..rows {
            let qkv = &work.qkv[r * n * 3 * d..(r + 1) * n * 3 * d];
            let o = &mut work.o[r * n * d..(r + 1) * n * d];
            for hh in 0..w.heads {
                let off = hh * dh;
                transpose_keys(&qkv[d..], 3 * d, off, dh, n, &mut work.kt);
                for i in 0..n {
                    attend::<FMA>(
                        &qkv[i * 3 * d + off..],
                        &work.kt,
                        &qkv[2 * d + off..],
                        3 * d,
                        &mut o[i * d + off..i * d + off + dh],
                        n,
                        &mut work.scores,
                    );
                }
            }
        }
        linear::<FMA>(&b.self_out, &work.o, m, &mut work.y)?;
        gated_add(&mut work.x, &work.y, d, n, mods, stride, 2 * d);
        if bi + 1 == blocks
            && let Some(k) = keep
        {
            keep_masked(&mut work.x, targets, w.mask_id, n, d, &mut work.sel);
            tn = k;
        }
        // From here on `tn` tokens per row, `mt` in all.
        let mt = rows * tn;
        let (x, h) = (&mut work.x[..mt * d], &mut work.h[..mt * d]);
        // Cross-attention to the history's keys and values.
        norm_modulate(x, h, d, tn, w.eps, at(3));
        linear::<FMA>(&b.cross_q, h, mt, &mut work.y)?;
        for r in 0..rows {
            let q = &work.y[r * tn * d..(r + 1) * tn * d];
            let v = &ctx.hv[r * t * d..(r + 1) * t * d];
            let o = &mut work.o[r * tn * d..(r + 1) * tn * d];
            for hh in 0..w.heads {
                let off = hh * dh;
                let kt = &ctx.hkt[(r * w.heads + hh) * dh * t..(r * w.heads + hh + 1) * dh * t];
                for i in 0..tn {
                    attend::<FMA>(
                        &q[i * d + off..],
                        kt,
                        &v[off..],
                        d,
                        &mut o[i * d + off..i * d + off + dh],
                        t,
                        &mut work.scores,
                    );
                }
            }
        }
        linear::<FMA>(&b.cross_out, &work.o, mt, &mut work.y)?;
        gated_add(x, &work.y, d, tn, mods, stride, 5 * d);
        // MLP.
        norm_modulate(x, h, d, tn, w.eps, at(6));
        linear::<FMA>(&b.fc, h, mt, &mut work.f)?;
        gelu_all(&mut work.f[..mt * b.fc.outputs]);
        linear::<FMA>(&b.proj, &work.f, mt, &mut work.y)?;
        gated_add(x, &work.y, d, tn, mods, stride, 8 * d);
    }
    let out = Modulation {
        mods: &ctx.out_mod,
        stride: 2 * d,
        shift: 0,
        scale: d,
    };
    let mt = rows * tn;
    norm_modulate(&work.x[..mt * d], &mut work.h[..mt * d], d, tn, w.eps, out);
    if tn == n {
        return linear::<FMA>(&w.head, &work.h, m, logits);
    }
    let width = w.width;
    fit(&mut work.lc, mt * width);
    linear::<FMA>(&w.head, &work.h, mt, &mut work.lc)?;
    logits.fill(f32::NAN);
    for (j, (&p, l)) in work.sel.iter().zip(work.lc.chunks_exact(width)).enumerate() {
        let at = ((j / tn) * n + p) * width;
        logits[at..at + width].copy_from_slice(l);
    }
    Ok(())
}

/// Whether the baseline copy of the loops fuses multiply-adds: aarch64's baseline (NEON) has
/// the instruction, x86_64's (SSE2) does not.
const BASELINE_FMA: bool = cfg!(target_arch = "aarch64");

/// The instruction sets the loops are compiled for, picked once per model at load.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Isa {
    /// The target's baseline (SSE2 on x86_64, NEON on aarch64).
    Baseline,
    /// x86_64 with AVX2 and FMA: the same code compiled 8 floats wide, its multiply-adds
    /// fused (so it rounds differently from x86_64's baseline copy).
    #[cfg(target_arch = "x86_64")]
    Avx2,
}

impl Isa {
    /// The widest set this CPU runs.
    pub(crate) fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            return Isa::Avx2;
        }
        Isa::Baseline
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn set_context_avx2(
    w: &Weights,
    history: &[u16],
    actions: &[[f32; 3]],
    ctx: &mut Context,
) -> Result<(), Fault> {
    set_context_body::<true>(w, history, actions, ctx)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn predict_avx2(
    w: &Weights,
    ctx: &Context,
    targets: &[u16],
    logits: &mut [f32],
    work: &mut Work,
    masked_only: bool,
) -> Result<(), Fault> {
    predict_body::<true>(w, ctx, targets, logits, work, masked_only)
}

/// Fills `ctx` for `rows` rows from their history ids `[rows, tau N]` and actions `[rows, 3]`.
pub(crate) fn set_context(
    isa: Isa,
    w: &Weights,
    history: &[u16],
    actions: &[[f32; 3]],
    ctx: &mut Context,
) -> Result<(), Fault> {
    match isa {
        #[cfg(target_arch = "x86_64")]
        #[allow(unsafe_code)]
        // SAFETY: `Isa::Avx2` is only made by `Isa::detect` on a CPU that has AVX2 and FMA.
        Isa::Avx2 => unsafe { set_context_avx2(w, history, actions, ctx) },
        Isa::Baseline => set_context_body::<BASELINE_FMA>(w, history, actions, ctx),
    }
}

/// Logits `[rows, N, width]` for target ids `[rows, N]` under `ctx`; with `masked_only`
/// those of the masked positions only, where every row has as many (the others NaN).
pub(crate) fn predict(
    isa: Isa,
    w: &Weights,
    ctx: &Context,
    targets: &[u16],
    logits: &mut [f32],
    work: &mut Work,
    masked_only: bool,
) -> Result<(), Fault> {
    match isa {
        #[cfg(target_arch = "x86_64")]
        #[allow(unsafe_code)]
        // SAFETY: `Isa::Avx2` is only made by `Isa::detect` on a CPU that has AVX2 and FMA.
        Isa::Avx2 => unsafe { predict_avx2(w, ctx, targets, logits, work, masked_only) },
        Isa::Baseline => predict_body::<BASELINE_FMA>(w, ctx, targets, logits, work, masked_only),
    }
}
