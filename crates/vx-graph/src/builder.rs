//! Declaring a graph: data objects, nodes with their ports and implementations, and verification.

use std::any::{Any, TypeId};
use std::marker::PhantomData;
use std::sync::Arc;

use crate::exec::{Ctx, KernelFn};
use crate::{GraphError, KernelError};

/// Where a node implementation runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Target {
    /// On a CPU worker thread of the pool.
    Cpu,
    /// On the GPU target: consecutive GPU nodes of a frame run as one batch on the GPU queue.
    Gpu,
}

/// A typed handle to a data object of a graph.
pub struct DataId<T> {
    pub(crate) index: usize,
    _type: PhantomData<fn() -> T>,
}

impl<T> Clone for DataId<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for DataId<T> {}

impl<T> std::fmt::Debug for DataId<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "DataId({})", self.index)
    }
}

type Init = Arc<dyn Fn() -> Box<dyn Any + Send + Sync> + Send + Sync>;

pub(crate) struct DataDecl {
    pub(crate) name: String,
    pub(crate) type_id: TypeId,
    pub(crate) type_name: &'static str,
    pub(crate) init: Init,
    /// Set by the caller before each run rather than produced by a node.
    pub(crate) external: bool,
    pub(crate) shape: Option<Vec<usize>>,
}

#[derive(Clone)]
pub(crate) struct Port {
    pub(crate) data: Result<usize, String>,
    pub(crate) type_id: TypeId,
    pub(crate) type_name: &'static str,
    pub(crate) shape: Option<Vec<usize>>,
}

pub(crate) struct NodeDecl {
    pub(crate) name: String,
    pub(crate) inputs: Vec<Port>,
    pub(crate) outputs: Vec<Port>,
    pub(crate) implementations: Vec<(Target, KernelFn)>,
}

/// Builds a graph; [`GraphBuilder::build`] verifies it.
#[derive(Default)]
pub struct GraphBuilder {
    pub(crate) data: Vec<DataDecl>,
    pub(crate) nodes: Vec<NodeDecl>,
}

impl GraphBuilder {
    /// An empty graph.
    pub fn new() -> Self {
        Self::default()
    }

    fn declare<T: Any + Send + Sync>(
        &mut self,
        name: &str,
        external: bool,
        init: impl Fn() -> T + Send + Sync + 'static,
    ) -> DataId<T> {
        let index = self.data.len();
        self.data.push(DataDecl {
            name: name.to_string(),
            type_id: TypeId::of::<T>(),
            type_name: std::any::type_name::<T>(),
            init: Arc::new(move || Box::new(init())),
            external,
            shape: None,
        });
        DataId { index, _type: PhantomData }
    }

    /// A data object produced by a node, allocated once per graph instance by `init`.
    pub fn data<T: Any + Send + Sync>(
        &mut self,
        name: &str,
        init: impl Fn() -> T + Send + Sync + 'static,
    ) -> DataId<T> {
        self.declare(name, false, init)
    }

    /// A graph input: set by the caller before each run (see [`crate::Instance::write`]).
    pub fn input<T: Any + Send + Sync>(
        &mut self,
        name: &str,
        init: impl Fn() -> T + Send + Sync + 'static,
    ) -> DataId<T> {
        self.declare(name, true, init)
    }

    /// Records the shape (e.g. `[width, height]`) of a data object, checked against the shapes
    /// nodes expect on their ports.
    pub fn set_shape<T>(&mut self, id: DataId<T>, shape: &[usize]) {
        self.data[id.index].shape = Some(shape.to_vec());
    }

    /// Starts declaring a node.
    pub fn node(&mut self, name: &str) -> NodeBuilder<'_> {
        NodeBuilder {
            graph: self,
            decl: NodeDecl {
                name: name.to_string(),
                inputs: Vec::new(),
                outputs: Vec::new(),
                implementations: Vec::new(),
            },
        }
    }

    fn find(&self, name: &str) -> Result<usize, String> {
        self.data.iter().position(|d| d.name == name).ok_or_else(|| name.to_string())
    }

    fn node_mut(&mut self, name: &str) -> Result<&mut NodeDecl, crate::GraphError> {
        self.nodes
            .iter_mut()
            .find(|n| n.name == name)
            .ok_or_else(|| crate::GraphError::UnknownNode(name.to_string()))
    }

    /// The typed handle of the data object called `name`, checking its type.
    pub fn handle<T: Any>(&self, name: &str) -> Result<DataId<T>, crate::GraphError> {
        let index = self
            .find(name)
            .map_err(|data| crate::GraphError::UnknownData { node: "(handle)".into(), data })?;
        let decl = &self.data[index];
        if decl.type_id != TypeId::of::<T>() {
            return Err(crate::GraphError::TypeMismatch {
                node: "(handle)".into(),
                data: decl.name.clone(),
                expected: std::any::type_name::<T>().into(),
                found: decl.type_name.into(),
            });
        }
        Ok(DataId { index, _type: PhantomData })
    }

    /// Adds an implementation for `target` to the node called `node` (e.g. a GPU kernel for a
    /// node a CPU crate declared).
    pub fn implement(
        &mut self,
        node: &str,
        target: Target,
        f: impl Fn(&Ctx<'_>) -> Result<(), KernelError> + Send + Sync + 'static,
    ) -> Result<(), crate::GraphError> {
        let decl = self.node_mut(node)?;
        decl.implementations.push((target, Arc::new(f)));
        Ok(())
    }

    /// Replaces every implementation of the node called `node` with `f` on `target`: how a user
    /// swaps in a custom stage.
    pub fn replace(
        &mut self,
        node: &str,
        target: Target,
        f: impl Fn(&Ctx<'_>) -> Result<(), KernelError> + Send + Sync + 'static,
    ) -> Result<(), crate::GraphError> {
        let decl = self.node_mut(node)?;
        decl.implementations = vec![(target, Arc::new(f))];
        Ok(())
    }

    /// Verifies the graph and chooses one implementation per node, preferring `preferred` where a
    /// node has it and falling back to the CPU.
    pub fn build(self, preferred: Target) -> Result<crate::Graph, GraphError> {
        crate::exec::Graph::verify(self, preferred)
    }
}

/// Declares one node's ports and implementations; [`NodeBuilder::add`] puts it in the graph.
pub struct NodeBuilder<'g> {
    graph: &'g mut GraphBuilder,
    decl: NodeDecl,
}

fn port<T: Any>(data: Result<usize, String>, shape: Option<&[usize]>) -> Port {
    Port {
        data,
        type_id: TypeId::of::<T>(),
        type_name: std::any::type_name::<T>(),
        shape: shape.map(<[usize]>::to_vec),
    }
}

impl NodeBuilder<'_> {
    /// The node reads `id`.
    pub fn reads<T: Any>(mut self, id: DataId<T>) -> Self {
        self.decl.inputs.push(port::<T>(Ok(id.index), None));
        self
    }

    /// The node writes `id` (it is the only producer).
    pub fn writes<T: Any>(mut self, id: DataId<T>) -> Self {
        self.decl.outputs.push(port::<T>(Ok(id.index), None));
        self
    }

    /// The node reads the data object called `name`, expected of type `T` (checked by `build`).
    pub fn reads_named<T: Any>(mut self, name: &str) -> Self {
        let data = self.graph.find(name);
        self.decl.inputs.push(port::<T>(data, None));
        self
    }

    /// The node writes the data object called `name`, expected of type `T`.
    pub fn writes_named<T: Any>(mut self, name: &str) -> Self {
        let data = self.graph.find(name);
        self.decl.outputs.push(port::<T>(data, None));
        self
    }

    /// The node reads `id` and expects it to have `shape`.
    pub fn reads_shaped<T: Any>(mut self, id: DataId<T>, shape: &[usize]) -> Self {
        self.decl.inputs.push(port::<T>(Ok(id.index), Some(shape)));
        self
    }

    /// An implementation of the node for `target`.
    pub fn kernel(
        mut self,
        target: Target,
        f: impl Fn(&Ctx<'_>) -> Result<(), KernelError> + Send + Sync + 'static,
    ) -> Self {
        self.decl.implementations.push((target, Arc::new(f)));
        self
    }

    /// Adds the node to the graph.
    pub fn add(self) {
        self.graph.nodes.push(self.decl);
    }
}
