//! Expression syntax for dynamics: the syntax tree (a flat arena) and its parser, shared by the
//! tool (which compiles it to a tape) and the checker (which evaluates it directly). Guarantees:
//! a parse either yields a tree whose variables are all known and whose constants are finite, or
//! an error with a 1-based column; parameters are substituted as constants at parse time.
//! Nothing here recurses, so no input can overflow the stack: expressions of any length parse,
//! and building, cloning, comparing and dropping a tree are loops; nesting deeper than
//! [`MAX_NESTING`] is a parse error at the column where the limit is crossed.

use std::collections::BTreeMap;
use std::fmt;

/// Deepest nesting the parser accepts. Each open parenthesis, function call, unary minus and `^`
/// exponent adds a level until it closes; `a + b + …` and `a * b * …` chains do not nest, so
/// their length is unlimited. The parser copes with any depth (its stack lives on the heap); the
/// limit makes an absurd file a clear error instead of an expensive read, and nobody writes
/// dynamics nested a thousand deep.
pub const MAX_NESTING: usize = 1000;

/// Longest expression source the parser accepts, in bytes (16 MiB: generated dynamics run to
/// megabytes, and reading one costs about 40 bytes of memory per source byte). Like
/// [`MAX_NESTING`], a reader limit: beyond it the parse fails before anything is allocated.
pub const MAX_EXPR_LEN: usize = 16 << 20;

/// One node of an [`Expr`]; operands are indices of earlier nodes of the same expression.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Node {
    Num(f64),
    /// `vars[i]` of [`parse`] (states, then inputs).
    Var(usize),
    Neg(usize),
    Bin(BinOp, usize, usize),
    /// Integer exponent (written as an integer literal, possibly negated).
    PowI(usize, i32),
    /// Real exponent: `a^b = exp(b·ln a)`, defined for `a > 0`.
    Pow(usize, usize),
    /// A function of one argument (`Func::arity() == 1`).
    Call1(Func, usize),
    /// A function of two arguments (`min`, `max`).
    Call2(Func, usize, usize),
}

impl Node {
    /// The node with every operand index moved by `by` (used when arenas are concatenated).
    fn shifted(self, by: usize) -> Node {
        match self {
            Node::Num(_) | Node::Var(_) => self,
            Node::Neg(a) => Node::Neg(a + by),
            Node::Bin(op, a, b) => Node::Bin(op, a + by, b + by),
            Node::PowI(a, k) => Node::PowI(a + by, k),
            Node::Pow(a, b) => Node::Pow(a + by, b + by),
            Node::Call1(f, a) => Node::Call1(f, a + by),
            Node::Call2(f, a, b) => Node::Call2(f, a + by, b + by),
        }
    }
}

/// A syntax tree stored as a flat arena in post-order: a node's operands come before it (the
/// left operand's whole subtree before the right one's), every node but the last is the operand
/// of exactly one later node, and the last node is the root. So a forward loop over [`nodes`]
/// evaluates the tree, a count over it counts occurrences, and two trees are equal exactly when
/// their arenas are (the layout is canonical: the parser and the constructors below both build
/// it). `Var(i)` indexes the variable list given to [`parse`] (states, then inputs).
///
/// [`nodes`]: Expr::nodes
#[derive(Clone, Debug, PartialEq)]
pub struct Expr {
    nodes: Vec<Node>,
}

impl Expr {
    /// The nodes in post-order (never empty; the last is the root).
    pub fn nodes(&self) -> &[Node] {
        &self.nodes
    }
    /// The root node (the last one).
    pub fn root(&self) -> &Node {
        &self.nodes[self.nodes.len() - 1]
    }
    pub fn num(v: f64) -> Expr {
        Expr {
            nodes: vec![Node::Num(v)],
        }
    }
    pub fn var(i: usize) -> Expr {
        Expr {
            nodes: vec![Node::Var(i)],
        }
    }
    /// `a op b` (constructors build exactly what they are given; only the parser folds
    /// literals).
    pub fn bin(op: BinOp, a: Expr, b: Expr) -> Expr {
        Expr::join(vec![a, b], |r| Node::Bin(op, r[0], r[1]))
    }
    pub fn powi(a: Expr, k: i32) -> Expr {
        Expr::join(vec![a], |r| Node::PowI(r[0], k))
    }
    pub fn pow(a: Expr, b: Expr) -> Expr {
        Expr::join(vec![a, b], |r| Node::Pow(r[0], r[1]))
    }
    /// `f(args…)`. Panics unless `args.len() == f.arity()` (a programming error: the parser
    /// checks arity and reports it with a column).
    pub fn call(f: Func, args: Vec<Expr>) -> Expr {
        assert_eq!(
            args.len(),
            f.arity(),
            "{} takes {} argument(s)",
            f.name(),
            f.arity()
        );
        if f.arity() == 1 {
            Expr::join(args, |r| Node::Call1(f, r[0]))
        } else {
            Expr::join(args, |r| Node::Call2(f, r[0], r[1]))
        }
    }
    /// Concatenate the operands' arenas (in order) and append the node that uses their roots.
    fn join(parts: Vec<Expr>, node: impl FnOnce(&[usize]) -> Node) -> Expr {
        let total = parts.iter().map(|p| p.nodes.len()).sum::<usize>() + 1;
        let mut nodes = Vec::with_capacity(total);
        let mut roots = Vec::with_capacity(parts.len());
        for p in parts {
            let by = nodes.len();
            nodes.extend(p.nodes.into_iter().map(|n| n.shifted(by)));
            roots.push(nodes.len() - 1);
        }
        nodes.push(node(&roots));
        Expr { nodes }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BinOp {
    Add,
    Sub,
    Mul,
    Div,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Func {
    Sin,
    Cos,
    Tan,
    Exp,
    Log,
    Sqrt,
    Tanh,
    Abs,
    Min,
    Max,
}

impl Func {
    pub fn from_name(s: &str) -> Option<Func> {
        Some(match s {
            "sin" => Func::Sin,
            "cos" => Func::Cos,
            "tan" => Func::Tan,
            "exp" => Func::Exp,
            "log" | "ln" => Func::Log,
            "sqrt" => Func::Sqrt,
            "tanh" => Func::Tanh,
            "abs" => Func::Abs,
            "min" => Func::Min,
            "max" => Func::Max,
            _ => return None,
        })
    }
    pub fn arity(self) -> usize {
        match self {
            Func::Min | Func::Max => 2,
            _ => 1,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Func::Sin => "sin",
            Func::Cos => "cos",
            Func::Tan => "tan",
            Func::Exp => "exp",
            Func::Log => "log",
            Func::Sqrt => "sqrt",
            Func::Tanh => "tanh",
            Func::Abs => "abs",
            Func::Min => "min",
            Func::Max => "max",
        }
    }
}

/// A parse error at a 1-based column of the source.
#[derive(Clone, Debug, PartialEq)]
pub struct ParseError {
    pub column: usize,
    pub message: String,
}

/// How a nesting-limit error starts (see [`ParseError::is_nesting_limit`]).
const NESTING_ERROR: &str = "nesting deeper than";
/// How a length-limit error starts (see [`ParseError::is_reader_limit`]).
const LENGTH_ERROR: &str = "expression longer than";

impl ParseError {
    /// Whether this is the [`MAX_NESTING`] limit (a reader limit, like JSON's recursion limit,
    /// rather than a mistake in the expression).
    pub fn is_nesting_limit(&self) -> bool {
        self.message.starts_with(NESTING_ERROR)
    }

    /// Whether this is a reader limit ([`MAX_NESTING`] or [`MAX_EXPR_LEN`]): the file is
    /// unreadable rather than the expression wrong.
    pub fn is_reader_limit(&self) -> bool {
        self.is_nesting_limit() || self.message.starts_with(LENGTH_ERROR)
    }

    /// The source line with a caret under the error column. Long sources (generated dynamics
    /// can run to megabytes) are cut to a window around the column, marked with `…`.
    pub fn caret(&self, src: &str) -> String {
        const BEFORE: usize = 60;
        const AFTER: usize = 20;
        let chars: Vec<char> = src.chars().collect();
        let at = self.column.saturating_sub(1);
        if chars.len() <= BEFORE + AFTER + 1 {
            return format!("  {}\n  {}^", src, " ".repeat(at));
        }
        let from = at.saturating_sub(BEFORE);
        let to = (at + AFTER + 1).min(chars.len());
        let head = if from > 0 { "…" } else { "" };
        let tail = if to < chars.len() { "…" } else { "" };
        let window: String = chars[from..to].iter().collect();
        format!(
            "  {head}{window}{tail}\n  {}^",
            " ".repeat(at - from + head.chars().count())
        )
    }
}

impl fmt::Display for ParseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "column {}: {}", self.column, self.message)
    }
}

#[derive(Clone, Debug, PartialEq)]
enum Tok {
    Num(f64),
    Ident(String),
    Op(char),
    LParen,
    RParen,
    Comma,
    End,
}

struct Lexer {
    toks: Vec<(Tok, usize)>,
}

fn lex(src: &str) -> Result<Lexer, ParseError> {
    let chars: Vec<char> = src.chars().collect();
    let mut toks = Vec::new();
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        let col = i + 1;
        if c.is_whitespace() {
            i += 1;
        } else if c.is_ascii_digit()
            || (c == '.' && chars.get(i + 1).is_some_and(|d| d.is_ascii_digit()))
        {
            let start = i;
            while i < chars.len() && (chars[i].is_ascii_digit() || chars[i] == '.') {
                i += 1;
            }
            if i < chars.len() && (chars[i] == 'e' || chars[i] == 'E') {
                let mut j = i + 1;
                if j < chars.len() && (chars[j] == '+' || chars[j] == '-') {
                    j += 1;
                }
                if j < chars.len() && chars[j].is_ascii_digit() {
                    i = j;
                    while i < chars.len() && chars[i].is_ascii_digit() {
                        i += 1;
                    }
                }
            }
            let text: String = chars[start..i].iter().collect();
            let v: f64 = text.parse().map_err(|_| ParseError {
                column: col,
                message: format!("malformed number '{text}'"),
            })?;
            if !v.is_finite() {
                return Err(ParseError {
                    column: col,
                    message: format!("number '{text}' is not finite"),
                });
            }
            toks.push((Tok::Num(v), col));
        } else if c.is_alphabetic() || c == '_' {
            let start = i;
            while i < chars.len() && (chars[i].is_alphanumeric() || chars[i] == '_') {
                i += 1;
            }
            toks.push((Tok::Ident(chars[start..i].iter().collect()), col));
        } else {
            let t = match c {
                '+' | '-' | '*' | '/' | '^' => Tok::Op(c),
                '(' => Tok::LParen,
                ')' => Tok::RParen,
                ',' => Tok::Comma,
                _ => {
                    return Err(ParseError {
                        column: col,
                        message: format!("unexpected character '{c}'"),
                    })
                }
            };
            toks.push((t, col));
            i += 1;
        }
    }
    toks.push((Tok::End, chars.len() + 1));
    Ok(Lexer { toks })
}

/// `-a` (a `Neg` node even for a literal: only the parser folds `-2` into a literal).
impl std::ops::Neg for Expr {
    type Output = Expr;
    fn neg(self) -> Expr {
        Expr::join(vec![self], |r| Node::Neg(r[0]))
    }
}

/// What the parser is about to read (a grammar rule to start).
#[derive(Clone, Copy)]
enum Goal {
    /// `expr := term (('+'|'-') term)*`
    Expr,
    /// `term := unary (('*'|'/') unary)*`
    Term,
    /// `unary := '-' unary | '+' unary | power`, `power := atom ('^' unary)?`
    /// (right-associative; `-x^2 = -(x^2)`)
    Unary,
    /// `atom := number | name | name '(' args ')' | '(' expr ')'`
    Atom,
}

/// Where to continue once the sub-expression being read is complete: the explicit stack of the
/// recursive-descent grammar above (so depth costs heap, not call stack). Frames marked
/// "nesting" hold one level of [`MAX_NESTING`].
enum Frame {
    /// In `expr`, after a term: look for `+` or `-`.
    Sum,
    /// In `expr`, after the right operand of `+`/`-` (operator, left operand).
    SumRhs(BinOp, usize),
    /// In `term`, after a unary: look for `*` or `/`.
    Product,
    /// In `term`, after the right operand (operator, left operand, column of the operator).
    ProductRhs(BinOp, usize, usize),
    /// After the operand of a unary minus (nesting).
    Negate,
    /// In `power`, after the atom: look for `^`.
    Power,
    /// After the exponent of `^` (base, column of the exponent; nesting).
    Exponent(usize, usize),
    /// After the expression inside parentheses (nesting).
    Paren,
    /// After an argument of a call (function, column of its name, arguments so far; nesting).
    Args(Func, usize, Vec<usize>),
}

enum Step {
    Start(Goal),
    /// A sub-expression is complete; its root is this node (always the last one pushed).
    Done(usize),
}

struct Parser<'a> {
    toks: Vec<(Tok, usize)>,
    pos: usize,
    vars: &'a [String],
    params: &'a BTreeMap<String, f64>,
    nodes: Vec<Node>,
    depth: usize,
}

impl Parser<'_> {
    fn peek(&self) -> &Tok {
        &self.toks[self.pos].0
    }
    fn col(&self) -> usize {
        self.toks[self.pos].1
    }
    fn next(&mut self) -> (Tok, usize) {
        let t = self.toks[self.pos].clone();
        if self.pos + 1 < self.toks.len() {
            self.pos += 1;
        }
        t
    }
    fn err<T>(&self, col: usize, msg: impl Into<String>) -> Result<T, ParseError> {
        Err(ParseError {
            column: col,
            message: msg.into(),
        })
    }
    fn push(&mut self, n: Node) -> Step {
        self.nodes.push(n);
        Step::Done(self.nodes.len() - 1)
    }
    /// Enter one nesting level opened by the token at `col`.
    fn open(&mut self, col: usize) -> Result<(), ParseError> {
        if self.depth >= MAX_NESTING {
            return self.err(
                col,
                format!(
                    "{NESTING_ERROR} {MAX_NESTING} levels (parentheses, function calls, unary \
                     minus and ^ each open one)"
                ),
            );
        }
        self.depth += 1;
        Ok(())
    }
    fn close(&mut self) {
        self.depth -= 1;
    }

    /// The whole expression: a loop over steps with an explicit stack of frames.
    fn run(&mut self) -> Result<usize, ParseError> {
        let mut stack = Vec::new();
        let mut step = Step::Start(Goal::Expr);
        loop {
            step = match step {
                Step::Start(goal) => self.start(goal, &mut stack)?,
                Step::Done(v) => {
                    debug_assert_eq!(v + 1, self.nodes.len());
                    match stack.pop() {
                        None => return Ok(v),
                        Some(frame) => self.resume(frame, v, &mut stack)?,
                    }
                }
            };
        }
    }

    fn start(&mut self, goal: Goal, stack: &mut Vec<Frame>) -> Result<Step, ParseError> {
        Ok(match goal {
            Goal::Expr => {
                stack.push(Frame::Sum);
                Step::Start(Goal::Term)
            }
            Goal::Term => {
                stack.push(Frame::Product);
                Step::Start(Goal::Unary)
            }
            Goal::Unary => match *self.peek() {
                Tok::Op('-') => {
                    let col = self.col();
                    self.next();
                    self.open(col)?;
                    stack.push(Frame::Negate);
                    Step::Start(Goal::Unary)
                }
                Tok::Op('+') => {
                    self.next();
                    Step::Start(Goal::Unary)
                }
                _ => {
                    stack.push(Frame::Power);
                    Step::Start(Goal::Atom)
                }
            },
            Goal::Atom => return self.atom(stack),
        })
    }

    fn atom(&mut self, stack: &mut Vec<Frame>) -> Result<Step, ParseError> {
        let (tok, col) = self.next();
        match tok {
            Tok::Num(v) => Ok(self.push(Node::Num(v))),
            Tok::LParen => {
                self.open(col)?;
                stack.push(Frame::Paren);
                Ok(Step::Start(Goal::Expr))
            }
            Tok::Ident(name) => {
                if let Tok::LParen = *self.peek() {
                    let Some(func) = Func::from_name(&name) else {
                        return self.err(col, format!("unknown function '{name}'"));
                    };
                    let paren = self.col();
                    self.next();
                    self.open(paren)?;
                    if *self.peek() != Tok::RParen {
                        stack.push(Frame::Args(func, col, Vec::new()));
                        return Ok(Step::Start(Goal::Expr));
                    }
                    return self.finish_call(func, col, Vec::new());
                }
                if let Some(i) = self.vars.iter().position(|v| *v == name) {
                    return Ok(self.push(Node::Var(i)));
                }
                if let Some(v) = self.params.get(&name) {
                    if !v.is_finite() {
                        return self.err(col, format!("parameter '{name}' is not finite"));
                    }
                    let v = *v;
                    return Ok(self.push(Node::Num(v)));
                }
                match name.as_str() {
                    "pi" => Ok(self.push(Node::Num(std::f64::consts::PI))),
                    _ if Func::from_name(&name).is_some() => {
                        self.err(col, format!("function '{name}' needs parentheses"))
                    }
                    _ => self.err(col, format!("unknown name '{name}'")),
                }
            }
            Tok::End => self.err(col, "unexpected end of expression"),
            Tok::RParen => self.err(col, "unexpected ')'"),
            Tok::Comma => self.err(col, "unexpected ','"),
            Tok::Op(c) => self.err(col, format!("unexpected operator '{c}'")),
        }
    }

    /// The closing parenthesis and arity of a call whose arguments have been read.
    fn finish_call(
        &mut self,
        func: Func,
        col: usize,
        args: Vec<usize>,
    ) -> Result<Step, ParseError> {
        self.close();
        match self.next() {
            (Tok::RParen, _) => {}
            (_, c) => return self.err(c, "expected ')' or ','"),
        }
        if args.len() != func.arity() {
            return self.err(
                col,
                format!(
                    "{} takes {} argument(s), got {}",
                    func.name(),
                    func.arity(),
                    args.len()
                ),
            );
        }
        Ok(self.push(if func.arity() == 1 {
            Node::Call1(func, args[0])
        } else {
            Node::Call2(func, args[0], args[1])
        }))
    }

    fn resume(
        &mut self,
        frame: Frame,
        v: usize,
        stack: &mut Vec<Frame>,
    ) -> Result<Step, ParseError> {
        Ok(match frame {
            Frame::Sum => match *self.peek() {
                Tok::Op(c @ ('+' | '-')) => {
                    self.next();
                    let op = if c == '+' { BinOp::Add } else { BinOp::Sub };
                    stack.push(Frame::SumRhs(op, v));
                    Step::Start(Goal::Term)
                }
                _ => Step::Done(v),
            },
            Frame::SumRhs(op, lhs) => {
                stack.push(Frame::Sum);
                self.push(Node::Bin(op, lhs, v))
            }
            Frame::Product => match *self.peek() {
                Tok::Op(c @ ('*' | '/')) => {
                    let col = self.col();
                    self.next();
                    let op = if c == '*' { BinOp::Mul } else { BinOp::Div };
                    stack.push(Frame::ProductRhs(op, v, col));
                    Step::Start(Goal::Unary)
                }
                _ => Step::Done(v),
            },
            Frame::ProductRhs(op, lhs, col) => {
                if op == BinOp::Div && self.nodes[v] == Node::Num(0.0) {
                    return self.err(col, "division by the literal zero");
                }
                stack.push(Frame::Product);
                self.push(Node::Bin(op, lhs, v))
            }
            Frame::Negate => {
                self.close();
                match self.nodes[v] {
                    // A negated literal is a literal (so `x^-2` has an integer exponent).
                    Node::Num(x) => {
                        self.nodes[v] = Node::Num(-x);
                        Step::Done(v)
                    }
                    _ => self.push(Node::Neg(v)),
                }
            }
            Frame::Power => match *self.peek() {
                Tok::Op('^') => {
                    let col = self.col();
                    self.next();
                    let exp_col = self.col();
                    self.open(col)?;
                    stack.push(Frame::Exponent(v, exp_col));
                    Step::Start(Goal::Unary)
                }
                _ => Step::Done(v),
            },
            Frame::Exponent(base, exp_col) => {
                self.close();
                match self.nodes[v] {
                    Node::Num(x) if x == x.trunc() && x.abs() <= 1024.0 => {
                        // The literal exponent becomes part of the PowI node.
                        self.nodes.pop();
                        self.push(Node::PowI(base, x as i32))
                    }
                    Node::Num(x) if !x.is_finite() => {
                        return self.err(exp_col, "non-finite exponent")
                    }
                    _ => self.push(Node::Pow(base, v)),
                }
            }
            Frame::Paren => {
                self.close();
                match self.next() {
                    (Tok::RParen, _) => Step::Done(v),
                    (_, c) => return self.err(c, "expected ')'"),
                }
            }
            Frame::Args(func, col, mut args) => {
                args.push(v);
                if let Tok::Comma = self.peek() {
                    self.next();
                    stack.push(Frame::Args(func, col, args));
                    Step::Start(Goal::Expr)
                } else {
                    return self.finish_call(func, col, args);
                }
            }
        })
    }
}

/// Parse `src` with variables `vars` (index order = `Var` index) and constant parameters.
pub fn parse(
    src: &str,
    vars: &[String],
    params: &BTreeMap<String, f64>,
) -> Result<Expr, ParseError> {
    if src.len() > MAX_EXPR_LEN {
        return Err(ParseError {
            column: 1,
            message: format!(
                "{LENGTH_ERROR} {MAX_EXPR_LEN} bytes ({} bytes): the parser's limit",
                src.len()
            ),
        });
    }
    let lexer = lex(src)?;
    let mut p = Parser {
        toks: lexer.toks,
        pos: 0,
        vars,
        params,
        nodes: Vec::new(),
        depth: 0,
    };
    p.run()?;
    match p.peek() {
        Tok::End => Ok(Expr { nodes: p.nodes }),
        _ => p.err(p.col(), "unexpected text after the expression"),
    }
}

/// How often variable `v` occurs in `e` (used to decide when an interval hull is exact).
pub fn occurrences(e: &Expr, v: usize) -> usize {
    // Every node is part of the tree exactly once (see `Expr`), so counting the arena counts
    // the occurrences in the tree.
    e.nodes.iter().filter(|n| **n == Node::Var(v)).count()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vars() -> Vec<String> {
        vec!["x1".into(), "x2".into(), "u".into()]
    }

    #[test]
    fn precedence_and_unary_minus() {
        let p = BTreeMap::new();
        let e = parse("-x1^2", &vars(), &p).unwrap();
        assert_eq!(e, -Expr::powi(Expr::var(0), 2));
        let e = parse("x1 + 2*x2", &vars(), &p).unwrap();
        assert!(matches!(e.root(), Node::Bin(BinOp::Add, _, _)));
        let e = parse("x1^0.5", &vars(), &p).unwrap();
        assert!(matches!(e.root(), Node::Pow(_, _)));
        let e = parse("1e-3*u", &vars(), &p).unwrap();
        assert_eq!(e, Expr::bin(BinOp::Mul, Expr::num(1e-3), Expr::var(2)));
    }

    #[test]
    fn errors_have_columns() {
        let p = BTreeMap::new();
        let e = parse("x1 + y", &vars(), &p).unwrap_err();
        assert_eq!(e.column, 6);
        assert!(e.message.contains("unknown name 'y'"));
        let e = parse("x1 / 0", &vars(), &p).unwrap_err();
        assert_eq!(e.column, 4);
        let e = parse("max(x1)", &vars(), &p).unwrap_err();
        assert!(e.message.contains("takes 2"));
        let e = parse("(x1 + x2", &vars(), &p).unwrap_err();
        assert!(e.message.contains("expected ')'"));
        let e = parse("1e999", &vars(), &p).unwrap_err();
        assert!(e.message.contains("not finite"));
        assert!(parse("x1 $ 2", &vars(), &p)
            .unwrap_err()
            .caret("x1 $ 2")
            .ends_with("   ^"));
        // A long source is shown as a window around the column, the caret still under it.
        let long = format!("{}$", "x1 + ".repeat(2000));
        let err = parse(&long, &vars(), &p).unwrap_err();
        assert_eq!(err.column, 10_001);
        let caret = err.caret(&long);
        let lines: Vec<&str> = caret.lines().collect();
        assert!(
            lines[0].starts_with("  …") && lines[0].ends_with('$'),
            "{caret}"
        );
        assert_eq!(lines[1].chars().count(), lines[0].chars().count());
        assert!(caret.len() < 200);
    }

    #[test]
    fn params_are_substituted() {
        let mut p = BTreeMap::new();
        p.insert("dt".to_string(), 0.1);
        let e = parse("dt*x1", &vars(), &p).unwrap();
        assert_eq!(e, Expr::bin(BinOp::Mul, Expr::num(0.1), Expr::var(0)));
    }

    #[test]
    fn exponents_associate_right_and_literals_fold() {
        let p = BTreeMap::new();
        let (x, num) = (Expr::var(0), Expr::num);
        // x^2^3 = x^(2^3): the exponent is not a literal, so a real power.
        assert_eq!(
            parse("x1^2^3", &vars(), &p).unwrap(),
            Expr::pow(x.clone(), Expr::powi(num(2.0), 3))
        );
        assert_eq!(
            parse("x1^-2", &vars(), &p).unwrap(),
            Expr::powi(x.clone(), -2)
        );
        assert_eq!(
            parse("x1^-(2)", &vars(), &p).unwrap(),
            Expr::powi(x.clone(), -2)
        );
        assert_eq!(parse("--2", &vars(), &p).unwrap(), num(2.0));
        assert_eq!(parse("+-+x1", &vars(), &p).unwrap(), -x.clone());
        assert_eq!(
            parse("-2^2", &vars(), &p).unwrap(),
            -Expr::powi(num(2.0), 2)
        );
        assert_eq!(
            parse("2^-3^2", &vars(), &p).unwrap(),
            Expr::pow(num(2.0), -Expr::powi(num(3.0), 2))
        );
        assert_eq!(
            parse("max(x1, -x2) - sin(u)/x1", &vars(), &p).unwrap(),
            Expr::bin(
                BinOp::Sub,
                Expr::call(Func::Max, vec![x.clone(), -Expr::var(1)]),
                Expr::bin(
                    BinOp::Div,
                    Expr::call(Func::Sin, vec![Expr::var(2)]),
                    x.clone()
                )
            )
        );
        // x^2048 is not an integer power (|k| > 1024).
        assert!(matches!(
            parse("x1^2048", &vars(), &p).unwrap().root(),
            Node::Pow(_, _)
        ));
    }

    #[test]
    fn expressions_beyond_the_length_limit_are_refused_before_lexing() {
        let p = BTreeMap::new();
        let at = format!("x1{}", " ".repeat(MAX_EXPR_LEN - 2));
        assert!(parse(&at, &vars(), &p).is_ok());
        let over = format!("{at} ");
        let e = parse(&over, &vars(), &p).unwrap_err();
        assert!(e.is_reader_limit() && !e.is_nesting_limit(), "{e}");
        assert!(e.message.contains("16777216 bytes"), "{e}");
    }

    #[test]
    fn long_chains_parse_and_nesting_is_limited() {
        let p = BTreeMap::new();
        // 100 000 terms: a left-deep tree of that depth, built without recursion.
        let src = format!("x1{}", " + 0*x2".repeat(99_999));
        let e = parse(&src, &vars(), &p).unwrap();
        assert_eq!(e.nodes().len(), 1 + 99_999 * 4);
        assert_eq!(occurrences(&e, 1), 99_999);
        let sum = e.clone();
        assert_eq!(sum, e);
        drop(sum);
        // MAX_NESTING levels are fine, one more is an error at the opening token.
        for (open, close) in [("(", ")"), ("sin(", ")"), ("-", ""), ("x1^", "")] {
            let ok = format!(
                "{}x1{}",
                open.repeat(MAX_NESTING),
                close.repeat(MAX_NESTING)
            );
            assert!(parse(&ok, &vars(), &p).is_ok(), "{open}");
            let n = MAX_NESTING + 1;
            let bad = format!("{}x1{}", open.repeat(n), close.repeat(n));
            let err = parse(&bad, &vars(), &p).unwrap_err();
            assert!(err.message.contains("nesting deeper than 1000"), "{err}");
            assert!(err.is_nesting_limit());
            let opener = if open == "sin(" { 4 } else { open.len() };
            let col = MAX_NESTING * open.len() + opener;
            assert_eq!(err.column, col, "{open}: {err}");
        }
        let deep = format!("{}x1{}", "(".repeat(10_000), ")".repeat(10_000));
        assert_eq!(parse(&deep, &vars(), &p).unwrap_err().column, 1001);
        // Levels close again: many shallow groups in a row are fine.
        let wide = "(x1)*".repeat(5000) + "1";
        assert!(parse(&wide, &vars(), &p).is_ok());
    }

    #[test]
    fn constructors_build_canonical_arenas() {
        let p = BTreeMap::new();
        let e = Expr::bin(
            BinOp::Add,
            Expr::bin(BinOp::Mul, Expr::num(2.0), Expr::var(0)),
            Expr::call(Func::Min, vec![Expr::var(1), Expr::powi(Expr::var(2), 3)]),
        );
        assert_eq!(parse("2*x1 + min(x2, u^3)", &vars(), &p).unwrap(), e);
        assert_eq!(
            e.nodes(),
            &[
                Node::Num(2.0),
                Node::Var(0),
                Node::Bin(BinOp::Mul, 0, 1),
                Node::Var(1),
                Node::Var(2),
                Node::PowI(4, 3),
                Node::Call2(Func::Min, 3, 5),
                Node::Bin(BinOp::Add, 2, 6),
            ]
        );
    }

    /// The recursive-descent parser this module had before it became iterative, kept as the
    /// reference the iterative one must match exactly (trees, messages, columns).
    mod reference {
        use super::super::*;

        struct P<'a> {
            toks: Vec<(Tok, usize)>,
            pos: usize,
            vars: &'a [String],
            params: &'a BTreeMap<String, f64>,
        }

        fn num(e: &Expr) -> Option<f64> {
            match e.root() {
                Node::Num(v) if e.nodes().len() == 1 => Some(*v),
                _ => None,
            }
        }

        impl P<'_> {
            fn peek(&self) -> &Tok {
                &self.toks[self.pos].0
            }
            fn col(&self) -> usize {
                self.toks[self.pos].1
            }
            fn next(&mut self) -> (Tok, usize) {
                let t = self.toks[self.pos].clone();
                if self.pos + 1 < self.toks.len() {
                    self.pos += 1;
                }
                t
            }
            fn err<T>(&self, col: usize, msg: impl Into<String>) -> Result<T, ParseError> {
                Err(ParseError {
                    column: col,
                    message: msg.into(),
                })
            }
            fn expr(&mut self) -> Result<Expr, ParseError> {
                let mut lhs = self.term()?;
                while let Tok::Op(c @ ('+' | '-')) = *self.peek() {
                    self.next();
                    let rhs = self.term()?;
                    let op = if c == '+' { BinOp::Add } else { BinOp::Sub };
                    lhs = Expr::bin(op, lhs, rhs);
                }
                Ok(lhs)
            }
            fn term(&mut self) -> Result<Expr, ParseError> {
                let mut lhs = self.unary()?;
                while let Tok::Op(c @ ('*' | '/')) = *self.peek() {
                    let col = self.col();
                    self.next();
                    let rhs = self.unary()?;
                    if c == '/' && num(&rhs) == Some(0.0) {
                        return self.err(col, "division by the literal zero");
                    }
                    let op = if c == '*' { BinOp::Mul } else { BinOp::Div };
                    lhs = Expr::bin(op, lhs, rhs);
                }
                Ok(lhs)
            }
            fn unary(&mut self) -> Result<Expr, ParseError> {
                match *self.peek() {
                    Tok::Op('-') => {
                        self.next();
                        let e = self.unary()?;
                        Ok(match num(&e) {
                            Some(v) => Expr::num(-v),
                            None => -e,
                        })
                    }
                    Tok::Op('+') => {
                        self.next();
                        self.unary()
                    }
                    _ => self.power(),
                }
            }
            fn power(&mut self) -> Result<Expr, ParseError> {
                let base = self.atom()?;
                if let Tok::Op('^') = *self.peek() {
                    self.next();
                    let exp_col = self.col();
                    let exp = self.unary()?;
                    return match num(&exp) {
                        Some(v) if v == v.trunc() && v.abs() <= 1024.0 => {
                            Ok(Expr::powi(base, v as i32))
                        }
                        Some(v) if !v.is_finite() => self.err(exp_col, "non-finite exponent"),
                        _ => Ok(Expr::pow(base, exp)),
                    };
                }
                Ok(base)
            }
            fn atom(&mut self) -> Result<Expr, ParseError> {
                let (tok, col) = self.next();
                match tok {
                    Tok::Num(v) => Ok(Expr::num(v)),
                    Tok::LParen => {
                        let e = self.expr()?;
                        match self.next() {
                            (Tok::RParen, _) => Ok(e),
                            (_, c) => self.err(c, "expected ')'"),
                        }
                    }
                    Tok::Ident(name) => {
                        if let Tok::LParen = *self.peek() {
                            let Some(func) = Func::from_name(&name) else {
                                return self.err(col, format!("unknown function '{name}'"));
                            };
                            self.next();
                            let mut args = Vec::new();
                            if *self.peek() != Tok::RParen {
                                loop {
                                    args.push(self.expr()?);
                                    match self.peek() {
                                        Tok::Comma => {
                                            self.next();
                                        }
                                        _ => break,
                                    }
                                }
                            }
                            match self.next() {
                                (Tok::RParen, _) => {}
                                (_, c) => return self.err(c, "expected ')' or ','"),
                            }
                            if args.len() != func.arity() {
                                return self.err(
                                    col,
                                    format!(
                                        "{} takes {} argument(s), got {}",
                                        func.name(),
                                        func.arity(),
                                        args.len()
                                    ),
                                );
                            }
                            return Ok(Expr::call(func, args));
                        }
                        if let Some(i) = self.vars.iter().position(|v| *v == name) {
                            return Ok(Expr::var(i));
                        }
                        if let Some(v) = self.params.get(&name) {
                            if !v.is_finite() {
                                return self.err(col, format!("parameter '{name}' is not finite"));
                            }
                            return Ok(Expr::num(*v));
                        }
                        match name.as_str() {
                            "pi" => Ok(Expr::num(std::f64::consts::PI)),
                            _ if Func::from_name(&name).is_some() => {
                                self.err(col, format!("function '{name}' needs parentheses"))
                            }
                            _ => self.err(col, format!("unknown name '{name}'")),
                        }
                    }
                    Tok::End => self.err(col, "unexpected end of expression"),
                    Tok::RParen => self.err(col, "unexpected ')'"),
                    Tok::Comma => self.err(col, "unexpected ','"),
                    Tok::Op(c) => self.err(col, format!("unexpected operator '{c}'")),
                }
            }
        }

        pub fn parse(
            src: &str,
            vars: &[String],
            params: &BTreeMap<String, f64>,
        ) -> Result<Expr, ParseError> {
            let lexer = lex(src)?;
            let mut p = P {
                toks: lexer.toks,
                pos: 0,
                vars,
                params,
            };
            let e = p.expr()?;
            match p.peek() {
                Tok::End => Ok(e),
                _ => p.err(p.col(), "unexpected text after the expression"),
            }
        }
    }

    /// splitmix64, so the comparison below is reproducible without a dev-dependency here.
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9E3779B97F4A7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
            z ^ (z >> 31)
        }
    }

    /// A random well-formed expression over the test variables (depth-limited).
    fn random_expr(rng: &mut Rng, depth: usize, out: &mut String) {
        let pick = |rng: &mut Rng, n: u64| (rng.next() % n) as usize;
        if depth == 0 || pick(rng, 3) == 0 {
            let atoms = [
                "x1", "x2", "u", "dt", "pi", "0", "2", "3", "0.5", "1e-3", "1024",
            ];
            out.push_str(atoms[pick(rng, atoms.len() as u64)]);
            return;
        }
        match pick(rng, 7) {
            0 | 1 => {
                random_expr(rng, depth - 1, out);
                out.push_str([" + ", "-", " * ", "/", "^", "^-"][pick(rng, 6)]);
                random_expr(rng, depth - 1, out);
            }
            2 => {
                out.push_str(["-", "+", "--"][pick(rng, 3)]);
                random_expr(rng, depth - 1, out);
            }
            3 => {
                out.push('(');
                random_expr(rng, depth - 1, out);
                out.push(')');
            }
            4 => {
                out.push_str(["sin(", "exp(", "sqrt(", "abs(", "tanh("][pick(rng, 5)]);
                random_expr(rng, depth - 1, out);
                out.push(')');
            }
            5 => {
                out.push_str(["min(", "max("][pick(rng, 2)]);
                random_expr(rng, depth - 1, out);
                out.push_str(", ");
                random_expr(rng, depth - 1, out);
                out.push(')');
            }
            _ => {
                random_expr(rng, depth - 1, out);
                out.push_str(["^2", "^-1", "^0.5", "^2^3", " / 0", "/-0"][pick(rng, 6)]);
            }
        }
    }

    #[test]
    fn iterative_parser_matches_the_recursive_reference() {
        const TOKS: [&str; 31] = [
            "x1", "x2", "u", "dt", "y", "pi", "0", "1", "2", "3", "0.5", "1e-3", "+", "-", "*",
            "/", "^", "(", ")", ",", "sin(", "max(", "min(", "abs(", "sqrt", "foo(", " ", "-2",
            "^-", "$", "(x1)",
        ];
        let mut p = BTreeMap::new();
        p.insert("dt".to_string(), 0.1);
        let mut rng = Rng(20261213);
        let (mut ok, mut bad) = (0, 0);
        for case in 0..200_000 {
            let mut src = String::new();
            if case % 2 == 0 {
                // Token soup: mostly errors, in every position.
                let len = 1 + (rng.next() % 24) as usize;
                for _ in 0..len {
                    src.push_str(TOKS[(rng.next() % TOKS.len() as u64) as usize]);
                }
            } else {
                // Well-formed, sometimes with one character changed.
                random_expr(&mut rng, 5, &mut src);
                if rng.next().is_multiple_of(3) {
                    let mut chars: Vec<char> = src.chars().collect();
                    let at = (rng.next() % chars.len() as u64) as usize;
                    let c = ['(', ')', ',', '^', '-', '*', ' ', 'x'][(rng.next() % 8) as usize];
                    if rng.next().is_multiple_of(2) {
                        chars[at] = c;
                    } else {
                        chars.insert(at, c);
                    }
                    src = chars.into_iter().collect();
                }
            }
            let want = reference::parse(&src, &vars(), &p);
            let got = parse(&src, &vars(), &p);
            assert_eq!(got, want, "{src:?}");
            if want.is_ok() {
                ok += 1;
            } else {
                bad += 1;
            }
        }
        // Both outcomes must be well represented, or the comparison proves little.
        assert!(ok > 50_000 && bad > 50_000, "ok {ok}, errors {bad}");
    }
}
