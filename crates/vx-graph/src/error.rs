//! The runtime's errors: [`GraphError`] for building and running a graph, [`KernelError`] for
//! what one kernel reports.

use std::error::Error;
use std::fmt;
use std::sync::Arc;

/// Why a graph cannot be built or run. Every variant names the node or data object concerned.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum GraphError {
    /// Two nodes have the same name.
    #[error("two nodes are named `{0}`")]
    DuplicateNode(String),
    /// No node has this name.
    #[error("the graph has no node `{0}`")]
    UnknownNode(String),
    /// A node names a data object that does not exist.
    #[error("node `{node}` uses `{data}`, which is not a data object of the graph")]
    UnknownData {
        /// The node.
        node: String,
        /// The missing name.
        data: String,
    },
    /// A port's type differs from the data object's.
    #[error("node `{node}` expects `{data}` to be {expected}, it is {found}")]
    TypeMismatch {
        /// The node.
        node: String,
        /// The data object.
        data: String,
        /// The port's type.
        expected: String,
        /// The data object's type.
        found: String,
    },
    /// A port's shape differs from the data object's.
    #[error("node `{node}` expects `{data}` of shape {expected:?}, it has {found:?}")]
    ShapeMismatch {
        /// The node.
        node: String,
        /// The data object.
        data: String,
        /// The port's shape.
        expected: Vec<usize>,
        /// The data object's shape.
        found: Vec<usize>,
    },
    /// A node reads a data object that nothing produces.
    #[error("node `{node}` reads `{data}`, which no node produces and which is not a graph input")]
    MissingProducer {
        /// The node.
        node: String,
        /// The data object.
        data: String,
    },
    /// Two nodes write the same data object.
    #[error("`{data}` is written by both `{}` and `{}`", nodes[0], nodes[1])]
    MultipleProducers {
        /// The data object.
        data: String,
        /// The two writers.
        nodes: [String; 2],
    },
    /// A node writes a graph input.
    #[error("node `{node}` writes `{data}`, a graph input")]
    WritesInput {
        /// The node.
        node: String,
        /// The input.
        data: String,
    },
    /// The nodes listed form or depend on a cycle.
    #[error("the graph has a cycle through {0:?}")]
    Cycle(Vec<String>),
    /// A node has no implementation at all.
    #[error("node `{0}` has no implementation")]
    NoImplementation(String),
    /// A kernel, or a pipeline's feed or collect step, failed.
    #[error("node `{node}` failed: {source}")]
    NodeFailed {
        /// The node (`input` for a pipeline's feed, `output of frame N` for its collect step).
        node: String,
        /// Why.
        #[source]
        source: KernelError,
    },
    /// A worker thread could not be started or stopped early.
    #[error("worker threads: {0}")]
    Thread(String),
}

/// Whether a node reads or writes a data object.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    /// Read by the node.
    Input,
    /// Written by the node.
    Output,
}

impl fmt::Display for Direction {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Direction::Input => "input",
            Direction::Output => "output",
        })
    }
}

/// Why a kernel failed. Kernels return `Result<(), KernelError>`; [`Ctx::read`](crate::Ctx::read)
/// and [`Ctx::write`](crate::Ctx::write) fail with the first two variants, a kernel's own error
/// goes in [`KernelError::Failed`] with its type kept as the source.
#[derive(Clone, Debug, thiserror::Error)]
pub enum KernelError {
    /// The kernel used a data object it did not declare on that side.
    #[error("node `{node}` did not declare `{data}` as an {direction}")]
    Undeclared {
        /// The node.
        node: String,
        /// The data object.
        data: String,
        /// The side it was used on.
        direction: Direction,
    },
    /// The data object holds another type than the [`DataId`](crate::DataId) says: the id
    /// belongs to another graph.
    #[error("`{data}` does not hold a {expected}: the data id is of another graph")]
    WrongType {
        /// The data object.
        data: String,
        /// The type the id asked for.
        expected: &'static str,
    },
    /// The kernel panicked; the panic's message.
    #[error("panicked: {0}")]
    Panicked(String),
    /// The kernel's own error.
    #[error(transparent)]
    Failed(Arc<dyn Error + Send + Sync>),
}

impl KernelError {
    /// A kernel's own error, its type kept as the source.
    pub fn failed(error: impl Error + Send + Sync + 'static) -> Self {
        Self::Failed(Arc::new(error))
    }

    /// A kernel's own error with only a message.
    pub fn msg(message: impl Into<String>) -> Self {
        Self::failed(Message(message.into()))
    }
}

impl From<String> for KernelError {
    fn from(message: String) -> Self {
        Self::msg(message)
    }
}

impl From<&str> for KernelError {
    fn from(message: &str) -> Self {
        Self::msg(message)
    }
}

/// Equal when of the same variant with the same fields; two [`KernelError::Failed`] are equal
/// when they print the same.
impl PartialEq for KernelError {
    fn eq(&self, other: &Self) -> bool {
        match (self, other) {
            (Self::Failed(a), Self::Failed(b)) => a.to_string() == b.to_string(),
            (
                Self::Undeclared { node, data, direction },
                Self::Undeclared { node: n, data: d, direction: r },
            ) => (node, data, direction) == (n, d, r),
            (Self::WrongType { data, expected }, Self::WrongType { data: d, expected: e }) => {
                (data, expected) == (d, e)
            }
            (Self::Panicked(a), Self::Panicked(b)) => a == b,
            _ => false,
        }
    }
}

impl Eq for KernelError {}

/// A failure that is only a message.
#[derive(Debug)]
struct Message(String);

impl fmt::Display for Message {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl Error for Message {}
