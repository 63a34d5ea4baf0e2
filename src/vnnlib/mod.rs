//! VNN-LIB properties as VNN-COMP writes them: `declare-const` of `X_i` (inputs) and `Y_j`
//! (outputs), `assert` with `<=` / `>=` between a variable and a number or two variables of the
//! same kind, and `and` / `or`; the conjunction of the assertions is the *violation* to search
//! for (`unsat` = the property holds). Guarantees: the parser never recurses (an explicit stack,
//! nesting limit `MAX_NESTING`), every error names the line; decimal literals are read as the
//! reals they denote: exactly when the literal is an f64, else as the enclosing interval of one
//! ulp each side, and each side of a comparison is used in the direction that keeps `unsat`
//! and `sat` sound (`verify`).

pub mod export;
pub mod lsnc;
pub mod verify;

use crate::error::InputError;
use crate::interval::Interval;

/// Deepest nesting of parentheses accepted.
pub const MAX_NESTING: usize = 1000;
/// The most disjuncts the normal form of a property may have.
pub const MAX_TERMS: usize = 100_000;

/// A variable: input `X_i` or output `Y_j`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Var {
    X(usize),
    Y(usize),
}

/// `Σ coef·Y ≤ rhs` over outputs (the real `rhs` lies in the interval).
#[derive(Clone, Debug, PartialEq)]
pub struct Atom {
    pub coef: Vec<(usize, f64)>,
    pub rhs: Interval,
    /// The source line (for messages and reports).
    pub line: usize,
}

/// One disjunct of the violation: an input box and output atoms, all to hold at once.
#[derive(Clone, Debug, PartialEq)]
pub struct Term {
    /// Box containing the real input box (each bound widened outward when inexact).
    pub outer: Vec<Interval>,
    /// Box inside the real input box (bounds moved inward when inexact): counterexamples are
    /// taken here. `None` when it is empty.
    pub inner: Option<Vec<Interval>>,
    /// Indices into `Property::atoms`.
    pub atoms: Vec<usize>,
}

/// A parsed property: the violation is the disjunction of `terms`.
#[derive(Clone, Debug, PartialEq)]
pub struct Property {
    pub n_inputs: usize,
    pub n_outputs: usize,
    pub atoms: Vec<Atom>,
    pub terms: Vec<Term>,
}

#[derive(Clone, Debug)]
enum Sx {
    Atom(String, usize),
    List(Vec<Sx>, usize),
}

/// Parse the text into top-level s-expressions (iterative).
fn sexprs(text: &str, file: &str) -> Result<Vec<Sx>, InputError> {
    let err = |line: usize, m: String| InputError::new(file, format!("line {line}"), m);
    let mut stack: Vec<(Vec<Sx>, usize)> = vec![(Vec::new(), 0)];
    for (ln, raw) in text.lines().enumerate() {
        let line = ln + 1;
        let code = raw.split(';').next().unwrap_or("");
        let mut chars = code.char_indices().peekable();
        while let Some((i, c)) = chars.next() {
            match c {
                '(' => {
                    if stack.len() > MAX_NESTING {
                        return Err(err(line, format!("nesting deeper than {MAX_NESTING}")));
                    }
                    stack.push((Vec::new(), line));
                }
                ')' => {
                    if stack.len() == 1 {
                        return Err(err(line, "unbalanced `)`".into()));
                    }
                    let (items, l) = stack.pop().expect("non-empty");
                    stack.last_mut().expect("root").0.push(Sx::List(items, l));
                }
                c if c.is_whitespace() => {}
                _ => {
                    let mut end = i + c.len_utf8();
                    while let Some(&(j, d)) = chars.peek() {
                        if d.is_whitespace() || d == '(' || d == ')' {
                            break;
                        }
                        end = j + d.len_utf8();
                        chars.next();
                    }
                    stack
                        .last_mut()
                        .expect("root")
                        .0
                        .push(Sx::Atom(code[i..end].to_string(), line));
                }
            }
        }
    }
    if stack.len() != 1 {
        let l = stack.last().map_or(0, |s| s.1);
        return Err(err(l, "unclosed `(`".into()));
    }
    Ok(stack.pop().expect("root").0)
}

/// The canonical decimal of a literal: (negative, digits without leading/trailing zeros,
/// decimal exponent of the last digit), or `None` if it is not a plain decimal number.
fn canonical(s: &str) -> Option<(bool, String, i64)> {
    let (neg, body) = match s.strip_prefix('-') {
        Some(b) => (true, b),
        None => (false, s.strip_prefix('+').unwrap_or(s)),
    };
    let (mant, exp) = match body.find(['e', 'E']) {
        Some(k) => (&body[..k], body[k + 1..].parse::<i64>().ok()?),
        None => (body, 0),
    };
    let (ip, fp) = match mant.find('.') {
        Some(k) => (&mant[..k], &mant[k + 1..]),
        None => (mant, ""),
    };
    if ip.is_empty() && fp.is_empty()
        || !ip.bytes().all(|b| b.is_ascii_digit())
        || !fp.bytes().all(|b| b.is_ascii_digit())
    {
        return None;
    }
    let mut digits: String = format!("{ip}{fp}");
    let mut e = exp.checked_sub(fp.len() as i64)?;
    let trimmed = digits.trim_start_matches('0').to_string();
    digits = trimmed;
    while digits.ends_with('0') {
        digits.pop();
        e += 1;
    }
    if digits.is_empty() {
        return Some((false, String::new(), 0));
    }
    Some((neg, digits, e))
}

/// The exact decimal expansion of a finite f64.
pub fn exact_decimal(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    // v = m·2^k with m odd: -k fractional digits suffice (none when k ≥ 0).
    let bits = v.abs().to_bits();
    let exp = ((bits >> 52) & 0x7ff) as i64;
    let mant = bits & ((1u64 << 52) - 1);
    let (m, k) = if exp == 0 {
        (mant, -1074)
    } else {
        (mant | (1u64 << 52), exp - 1075)
    };
    let tz = m.trailing_zeros() as i64;
    let k = k + tz;
    let prec = if k < 0 { (-k) as usize } else { 0 };
    let s = format!("{:.*}", prec, v);
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// The real number a literal denotes, enclosed: a point when the literal is exactly an f64.
pub fn parse_number(s: &str) -> Option<Interval> {
    let c = canonical(s)?;
    let v: f64 = s.parse().ok()?;
    if !v.is_finite() {
        return None;
    }
    if canonical(&exact_decimal(v)) == Some(c) {
        Some(Interval::point(v))
    } else {
        Some(Interval::new(v.next_down(), v.next_up()))
    }
}

fn var_of(name: &str) -> Option<Var> {
    let (kind, idx) = name.split_at_checked(2)?;
    let i: usize = idx.parse().ok()?;
    if idx != i.to_string() {
        return None;
    }
    match kind {
        "X_" => Some(Var::X(i)),
        "Y_" => Some(Var::Y(i)),
        _ => None,
    }
}

/// A literal of the formula language after parsing.
#[derive(Clone, Debug)]
enum Lit {
    /// `Σ coef·Y ≤ rhs`.
    Out(usize),
    /// `X_i ≤ rhs` (`upper`) or `X_i ≥ rhs`.
    In {
        i: usize,
        upper: bool,
        rhs: Interval,
    },
    /// A comparison of numbers: true or false.
    Const(bool),
}

/// Parse a property for a graph with `n_inputs` inputs and `n_outputs` outputs.
pub fn parse(
    text: &str,
    file: &str,
    n_inputs: usize,
    n_outputs: usize,
) -> Result<Property, InputError> {
    let err = |line: usize, m: String| InputError::new(file, format!("line {line}"), m);
    let top = sexprs(text, file)?;
    let mut declared = std::collections::BTreeSet::new();
    let mut atoms: Vec<Atom> = Vec::new();
    let mut lits: Vec<Lit> = Vec::new();
    // The conjunction of the assertions as a DNF over literal indices.
    let mut dnf: Vec<Vec<usize>> = vec![Vec::new()];
    for sx in &top {
        let (items, line) = match sx {
            Sx::List(items, l) => (items, *l),
            Sx::Atom(a, l) => return Err(err(*l, format!("unexpected `{a}` at top level"))),
        };
        let head = match items.first() {
            Some(Sx::Atom(h, _)) => h.as_str(),
            _ => return Err(err(line, "expected a command".into())),
        };
        match head {
            "declare-const" => {
                let (name, ty) = match (items.get(1), items.get(2), items.len()) {
                    (Some(Sx::Atom(n, _)), Some(Sx::Atom(t, _)), 3) => (n, t),
                    _ => return Err(err(line, "expected (declare-const NAME Real)".into())),
                };
                if ty != "Real" {
                    return Err(err(line, format!("`{name}` has type {ty}, expected Real")));
                }
                let v = var_of(name).ok_or_else(|| {
                    err(
                        line,
                        format!("`{name}` is neither an input X_i nor an output Y_j"),
                    )
                })?;
                match v {
                    Var::X(i) if i >= n_inputs => {
                        return Err(err(
                            line,
                            format!(
                                "`{name}`: the network has {n_inputs} inputs (X_0..X_{})",
                                n_inputs.saturating_sub(1)
                            ),
                        ))
                    }
                    Var::Y(j) if j >= n_outputs => {
                        return Err(err(
                            line,
                            format!(
                                "`{name}`: the network has {n_outputs} outputs (Y_0..Y_{})",
                                n_outputs.saturating_sub(1)
                            ),
                        ))
                    }
                    _ => {}
                }
                if !declared.insert(v) {
                    return Err(err(line, format!("`{name}` is declared twice")));
                }
            }
            "assert" => {
                if items.len() != 2 {
                    return Err(err(line, "expected (assert FORMULA)".into()));
                }
                let f = formula(&items[1], file, &declared, &mut atoms, &mut lits)?;
                dnf = and_dnf(&dnf, &f).ok_or_else(|| {
                    err(
                        line,
                        format!("the property has more than {MAX_TERMS} disjuncts"),
                    )
                })?;
            }
            other => return Err(err(line, format!("unknown command `{other}`"))),
        }
    }
    // Each disjunct: its input box and output atoms.
    let mut terms = Vec::new();
    'terms: for conj in &dnf {
        let mut lo = vec![f64::NEG_INFINITY; n_inputs];
        let mut hi = vec![f64::INFINITY; n_inputs];
        let mut lo_in = vec![f64::NEG_INFINITY; n_inputs];
        let mut hi_in = vec![f64::INFINITY; n_inputs];
        let mut outs = Vec::new();
        for &k in conj {
            match &lits[k] {
                Lit::Const(true) => {}
                Lit::Const(false) => continue 'terms,
                Lit::Out(a) => outs.push(*a),
                Lit::In { i, upper, rhs } => {
                    if *upper {
                        hi[*i] = hi[*i].min(rhs.hi);
                        hi_in[*i] = hi_in[*i].min(rhs.lo);
                    } else {
                        lo[*i] = lo[*i].max(rhs.lo);
                        lo_in[*i] = lo_in[*i].max(rhs.hi);
                    }
                }
            }
        }
        if let Some(i) = (0..n_inputs).find(|&i| !lo[i].is_finite() || !hi[i].is_finite()) {
            return Err(InputError::new(
                file,
                format!("X_{i}"),
                "the input has no lower or no upper bound in some disjunct (a bounded box is \
                 needed)",
            ));
        }
        if (0..n_inputs).any(|i| lo[i] > hi[i]) {
            // An empty box: this disjunct has no point at all.
            continue;
        }
        outs.sort_unstable();
        outs.dedup();
        let outer: Vec<Interval> = (0..n_inputs).map(|i| Interval::new(lo[i], hi[i])).collect();
        let inner = (0..n_inputs).all(|i| lo_in[i] <= hi_in[i]).then(|| {
            (0..n_inputs)
                .map(|i| Interval::new(lo_in[i], hi_in[i]))
                .collect()
        });
        terms.push(Term {
            outer,
            inner,
            atoms: outs,
        });
    }
    Ok(Property {
        n_inputs,
        n_outputs,
        atoms,
        terms,
    })
}

/// The DNF of `a ∧ b`, or `None` beyond `MAX_TERMS`.
fn and_dnf(a: &[Vec<usize>], b: &[Vec<usize>]) -> Option<Vec<Vec<usize>>> {
    if a.len().checked_mul(b.len())? > MAX_TERMS {
        return None;
    }
    let mut out = Vec::with_capacity(a.len() * b.len());
    for x in a {
        for y in b {
            let mut t = x.clone();
            t.extend(y);
            out.push(t);
        }
    }
    Some(out)
}

/// A comparison's side: a declared variable or a number.
enum Side {
    V(Var),
    N(Interval),
}

/// The DNF (over literal indices) of one formula, built bottom-up with an explicit stack.
fn formula(
    f: &Sx,
    file: &str,
    declared: &std::collections::BTreeSet<Var>,
    atoms: &mut Vec<Atom>,
    lits: &mut Vec<Lit>,
) -> Result<Vec<Vec<usize>>, InputError> {
    let err = |line: usize, m: String| InputError::new(file, format!("line {line}"), m);
    // Post-order: (node, children visited?).
    let mut work: Vec<(&Sx, bool)> = vec![(f, false)];
    let mut done: Vec<Vec<Vec<usize>>> = Vec::new();
    while let Some((node, visited)) = work.pop() {
        let (items, line) = match node {
            Sx::List(items, l) => (items, *l),
            Sx::Atom(a, l) => return Err(err(*l, format!("expected a formula, found `{a}`"))),
        };
        let head = match items.first() {
            Some(Sx::Atom(h, _)) => h.as_str(),
            _ => return Err(err(line, "expected an operator".into())),
        };
        match head {
            "and" | "or" => {
                let args = &items[1..];
                if !visited {
                    work.push((node, true));
                    for a in args.iter().rev() {
                        work.push((a, false));
                    }
                    continue;
                }
                let parts = done.split_off(done.len() - args.len());
                let combined = if head == "and" {
                    parts
                        .iter()
                        .try_fold(vec![Vec::new()], |acc, p| and_dnf(&acc, p))
                } else {
                    let total: usize = parts.iter().map(|p| p.len()).sum();
                    (total <= MAX_TERMS).then(|| parts.into_iter().flatten().collect())
                };
                done.push(combined.ok_or_else(|| {
                    err(
                        line,
                        format!("the property has more than {MAX_TERMS} disjuncts"),
                    )
                })?);
            }
            "<=" | ">=" => {
                if items.len() != 3 {
                    return Err(err(line, format!("`{head}` takes two arguments")));
                }
                let side = |s: &Sx| -> Result<Side, InputError> {
                    match s {
                        Sx::Atom(a, l) => {
                            if let Some(v) = var_of(a) {
                                if !declared.contains(&v) {
                                    return Err(err(*l, format!("`{a}` is not declared")));
                                }
                                Ok(Side::V(v))
                            } else if let Some(n) = parse_number(a) {
                                Ok(Side::N(n))
                            } else {
                                Err(err(
                                    *l,
                                    format!("`{a}` is not a declared variable or a number"),
                                ))
                            }
                        }
                        Sx::List(_, l) => Err(err(
                            *l,
                            "only variables and numbers may be compared (no arithmetic terms)"
                                .into(),
                        )),
                    }
                };
                let (mut a, mut b) = (side(&items[1])?, side(&items[2])?);
                if head == ">=" {
                    std::mem::swap(&mut a, &mut b);
                }
                // a ≤ b
                let lit =
                    match (a, b) {
                        (Side::N(p), Side::N(q)) => {
                            if p.hi <= q.lo {
                                Lit::Const(true)
                            } else if p.lo > q.hi {
                                Lit::Const(false)
                            } else {
                                return Err(err(
                                    line,
                                    "a comparison of two numbers that cannot be decided".into(),
                                ));
                            }
                        }
                        (Side::V(Var::X(i)), Side::N(r)) => Lit::In {
                            i,
                            upper: true,
                            rhs: r,
                        },
                        (Side::N(r), Side::V(Var::X(i))) => Lit::In {
                            i,
                            upper: false,
                            rhs: r,
                        },
                        (Side::V(Var::Y(j)), Side::N(r)) => {
                            atoms.push(Atom {
                                coef: vec![(j, 1.0)],
                                rhs: r,
                                line,
                            });
                            Lit::Out(atoms.len() - 1)
                        }
                        (Side::N(r), Side::V(Var::Y(j))) => {
                            atoms.push(Atom {
                                coef: vec![(j, -1.0)],
                                rhs: -r,
                                line,
                            });
                            Lit::Out(atoms.len() - 1)
                        }
                        (Side::V(Var::Y(j)), Side::V(Var::Y(k))) => {
                            atoms.push(Atom {
                                coef: vec![(j, 1.0), (k, -1.0)],
                                rhs: Interval::ZERO,
                                line,
                            });
                            Lit::Out(atoms.len() - 1)
                        }
                        _ => return Err(err(
                            line,
                            "comparisons between inputs, or between an input and an output, are \
                             not supported"
                                .into(),
                        )),
                    };
                lits.push(lit);
                done.push(vec![vec![lits.len() - 1]]);
            }
            other => return Err(err(line, format!("unknown operator `{other}`"))),
        }
    }
    Ok(done.pop().expect("one formula"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn literals_are_exact_or_enclosed() {
        assert_eq!(parse_number("0.5"), Some(Interval::point(0.5)));
        assert_eq!(parse_number("-2"), Some(Interval::point(-2.0)));
        assert_eq!(parse_number("1e-3").map(|i| i.is_point()), Some(false));
        let t = parse_number("0.1").unwrap();
        assert!(t.lo < 0.1 && 0.1 < t.hi);
        assert_eq!(
            parse_number(&exact_decimal(0.1)),
            Some(Interval::point(0.1))
        );
        for v in [1e-300, 5e-324, 123.456, -7.25e10, 1.0 / 3.0] {
            assert_eq!(
                parse_number(&exact_decimal(v)),
                Some(Interval::point(v)),
                "{v}"
            );
        }
        assert_eq!(parse_number("abc"), None);
    }
}
