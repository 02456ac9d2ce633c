//! ORB-SLAM2's quadtree distribution: split the level into nodes until there are as many nodes as
//! features wanted, then keep the strongest corner of each node.
//!
//! The node list is ORB-SLAM2's `std::list` with its exact order of pushes and erases, so the
//! output order matches. One detail cannot be reproduced: ORB-SLAM2 sorts equal-sized nodes by
//! their heap addresses; here they are ordered by creation, which is what addresses usually give.

/// A point to distribute: position in the distribution area (pixels) and response.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Candidate {
    /// x, pixels from the area's left edge.
    pub x: f32,
    /// y, pixels from the area's top edge.
    pub y: f32,
    /// FAST score.
    pub response: f32,
}

/// A node of the tree: its corners and its points, `keys[start..start + len]` of the list's one
/// key buffer (a node's children partition its range in place, keeping the points' order).
#[derive(Clone, Copy, Debug, Default)]
struct Node {
    ul: (i32, i32),
    ur: (i32, i32),
    bl: (i32, i32),
    br: (i32, i32),
    start: u32,
    len: u32,
    no_more: bool,
    prev: usize,
    next: usize,
    alive: bool,
    created: u64,
}

const NIL: usize = usize::MAX;

/// A point in a node's range: where it is, its response and which candidate it is, so that
/// splitting a node and choosing its best point read the range in order instead of looking every
/// point up.
#[derive(Clone, Copy, Debug, Default)]
struct Key {
    x: f32,
    y: f32,
    response: f32,
    index: u32,
}

/// A doubly linked list in an arena, with `std::list` semantics for push_front and erase.
#[derive(Clone, Debug, Default)]
struct NodeList {
    nodes: Vec<Node>,
    /// The points of every node, each node's in one range.
    keys: Vec<Key>,
    scratch: Vec<Key>,
    quadrants: Vec<u8>,
    head: usize,
    tail: usize,
    len: usize,
    counter: u64,
}

impl NodeList {
    /// Empties the list, keeping its buffers.
    fn reset(&mut self) {
        self.nodes.clear();
        self.keys.clear();
        (self.head, self.tail, self.len, self.counter) = (NIL, NIL, 0, 0);
    }

    fn push(&mut self, mut node: Node, front: bool) -> usize {
        node.alive = true;
        node.created = self.counter;
        self.counter += 1;
        let id = self.nodes.len();
        if front {
            node.prev = NIL;
            node.next = self.head;
            if self.head != NIL {
                self.nodes[self.head].prev = id;
            } else {
                self.tail = id;
            }
            self.nodes.push(node);
            self.head = id;
        } else {
            node.next = NIL;
            node.prev = self.tail;
            if self.tail != NIL {
                self.nodes[self.tail].next = id;
            } else {
                self.head = id;
            }
            self.nodes.push(node);
            self.tail = id;
        }
        self.len += 1;
        id
    }

    /// Removes `id`, returning the node after it.
    fn erase(&mut self, id: usize) -> usize {
        let (prev, next) = (self.nodes[id].prev, self.nodes[id].next);
        if prev != NIL {
            self.nodes[prev].next = next;
        } else {
            self.head = next;
        }
        if next != NIL {
            self.nodes[next].prev = prev;
        } else {
            self.tail = prev;
        }
        self.nodes[id].alive = false;
        self.len -= 1;
        next
    }

    fn keys(&self, node: &Node) -> &[Key] {
        &self.keys[node.start as usize..(node.start + node.len) as usize]
    }

    /// The four children of node `id`, its range partitioned among them in place (stable).
    fn divide(&mut self, id: usize) -> [Node; 4] {
        let node = self.nodes[id];
        // ORB-SLAM2's `ceil(width / 2.0f)`, in integers (exact: `(a + 1) >> 1` is `⌈a / 2⌉`).
        let half_x = (node.ur.0 - node.ul.0 + 1) >> 1;
        let half_y = (node.br.1 - node.ul.1 + 1) >> 1;
        let mut n = [Node::default(); 4];
        n[0].ul = node.ul;
        n[0].ur = (node.ul.0 + half_x, node.ul.1);
        n[0].bl = (node.ul.0, node.ul.1 + half_y);
        n[0].br = (node.ul.0 + half_x, node.ul.1 + half_y);
        n[1].ul = n[0].ur;
        n[1].ur = node.ur;
        n[1].bl = n[0].br;
        n[1].br = (node.ur.0, node.ul.1 + half_y);
        n[2].ul = n[0].bl;
        n[2].ur = n[0].br;
        n[2].bl = node.bl;
        n[2].br = (n[0].br.0, node.bl.1);
        n[3].ul = n[2].ur;
        n[3].ur = n[1].br;
        n[3].bl = n[2].br;
        n[3].br = node.br;
        let (split_x, split_y) = (n[0].ur.0 as f32, n[0].br.1 as f32);
        // Quadrants 0 1 / 2 3: right adds 1, bottom adds 2.
        let range = node.start as usize..(node.start + node.len) as usize;
        self.quadrants.clear();
        self.quadrants.extend(
            self.keys[range.clone()].iter().map(|k| u8::from(k.x >= split_x) | u8::from(k.y >= split_y) << 1),
        );
        // A stable partition, one pass per quadrant: every key is written at the cursor, which
        // moves on only for keys of that quadrant (per-quadrant cursors in memory would make
        // each write wait for the previous one).
        self.scratch.clear();
        self.scratch.resize(range.len() + 1, Key::default());
        let mut cursor = 0;
        for (q, child) in n.iter_mut().enumerate() {
            let first = cursor;
            for (&k, &code) in self.keys[range.clone()].iter().zip(&self.quadrants) {
                if let Some(slot) = self.scratch.get_mut(cursor) {
                    *slot = k;
                }
                cursor += usize::from(usize::from(code) == q);
            }
            child.start = node.start + first as u32;
            child.len = (cursor - first) as u32;
            child.no_more = child.len == 1;
        }
        self.scratch.truncate(range.len());
        self.keys[range].copy_from_slice(&self.scratch);
        n
    }

    /// Divides node `id` and pushes its non-empty children to the front, noting `(size, id)` of
    /// those with more than one point in `expandable`; the caller erases `id`.
    fn split(&mut self, id: usize, expandable: &mut Vec<(usize, usize)>) {
        for child in self.divide(id) {
            let size = child.len as usize;
            if size > 0 {
                let child_id = self.push(child, true);
                if size > 1 {
                    expandable.push((size, child_id));
                }
            }
        }
    }
}

/// The quadtree's working memory, kept from call to call so that distributing allocates nothing
/// once its buffers have grown to a level's size; after [`Quadtree::distribute`] it holds the
/// indices it kept.
#[derive(Clone, Debug, Default)]
pub struct Quadtree {
    list: NodeList,
    which: Vec<u32>,
    expandable: Vec<(usize, usize)>,
    previous: Vec<(usize, usize)>,
    kept: Vec<usize>,
}

impl Quadtree {
    /// The indices the last [`Quadtree::distribute`] kept, in ORB-SLAM2's order.
    pub fn kept(&self) -> &[usize] {
        &self.kept
    }

    /// Distributes `points` inside `[0, width) × [0, height)` (pixels) into at least `wanted`
    /// nodes (when there are enough points) and keeps the index of the strongest point of each
    /// node, in ORB-SLAM2's order; returns them (also [`Quadtree::kept`]).
    pub fn distribute(&mut self, points: &[Candidate], width: i32, height: i32, wanted: usize) -> &[usize] {
        let Self { list, which, expandable, previous, kept } = self;
        kept.clear();
        if points.is_empty() || width <= 0 || height <= 0 {
            return kept;
        }
        list.reset();
        let n_initial = ((width as f32 / height as f32).round() as i32).max(1);
        let h_x = width as f32 / n_initial as f32;
        // The initial node of each point (ORB-SLAM2 divides, then truncates), computed once.
        which.clear();
        which.extend(points.iter().map(|p| ((p.x / h_x) as u32).min(n_initial as u32 - 1)));
        // Each initial node's keys, in the points' order: one pass per node (few; see `divide`).
        list.keys.reserve(points.len());
        for i in 0..n_initial {
            let start = list.keys.len() as u32;
            let mine = points.iter().zip(which.iter()).enumerate().filter(|&(_, (_, &w))| w == i as u32);
            list.keys.extend(mine.map(|(k, (p, _))| Key {
                x: p.x,
                y: p.y,
                response: p.response,
                index: k as u32,
            }));
            let (x0, x1) = ((h_x * i as f32) as i32, (h_x * (i + 1) as f32) as i32);
            let node = Node {
                ul: (x0, 0),
                ur: (x1, 0),
                bl: (x0, height),
                br: (x1, height),
                start,
                len: list.keys.len() as u32 - start,
                ..Default::default()
            };
            list.push(node, false);
        }
        let mut it = list.head;
        while it != NIL {
            let size = list.nodes[it].len;
            if size == 1 {
                list.nodes[it].no_more = true;
                it = list.nodes[it].next;
            } else if size == 0 {
                it = list.erase(it);
            } else {
                it = list.nodes[it].next;
            }
        }

        let mut finish = false;
        while !finish {
            let previous_len = list.len;
            let mut it = list.head;
            expandable.clear();
            while it != NIL {
                if list.nodes[it].no_more {
                    it = list.nodes[it].next;
                    continue;
                }
                list.split(it, expandable);
                it = list.erase(it);
            }
            if list.len >= wanted || list.len == previous_len {
                finish = true;
            } else if list.len + expandable.len() * 3 > wanted {
                while !finish {
                    let previous_len = list.len;
                    std::mem::swap(previous, expandable);
                    expandable.clear();
                    // ORB-SLAM2 sorts (size, address) pairs ascending and walks them from the back.
                    previous.sort_by_key(|&(size, id)| (size, list.nodes[id].created));
                    for &(_, id) in previous.iter().rev() {
                        list.split(id, expandable);
                        list.erase(id);
                        if list.len >= wanted {
                            break;
                        }
                    }
                    if list.len >= wanted || list.len == previous_len {
                        finish = true;
                    }
                }
            }
        }

        let mut it = list.head;
        while it != NIL {
            let node = &list.nodes[it];
            let keys = list.keys(node);
            let mut best = &keys[0];
            for k in &keys[1..] {
                if k.response > best.response {
                    best = k;
                }
            }
            kept.push(best.index as usize);
            it = node.next;
        }
        kept
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_the_strongest_point_per_region() {
        // Two clusters far apart, each with a clear winner.
        let points = vec![
            Candidate { x: 10.0, y: 10.0, response: 5.0 },
            Candidate { x: 11.0, y: 10.0, response: 9.0 },
            Candidate { x: 190.0, y: 90.0, response: 7.0 },
            Candidate { x: 191.0, y: 91.0, response: 3.0 },
        ];
        // One tree for every call: what a call keeps does not depend on the calls before.
        let mut tree = Quadtree::default();
        let mut kept = tree.distribute(&points, 200, 100, 2).to_vec();
        kept.sort_unstable();
        assert_eq!(kept, vec![1, 2]);
        // Asking for more than there are splits until every point is alone or splitting stops
        // helping: the two pairs here are a pixel apart and stay together, as in ORB-SLAM2.
        assert!(tree.distribute(&points, 200, 100, 10).len() >= 2);
        assert!(tree.distribute(&[], 200, 100, 10).is_empty());
        let mut again = tree.distribute(&points, 200, 100, 2).to_vec();
        again.sort_unstable();
        assert_eq!(again, kept);
    }

    #[test]
    fn spreads_points_over_the_area() {
        // A dense grid: the result covers all four quadrants evenly.
        let points: Vec<Candidate> = (0..2000)
            .map(|i| Candidate {
                x: (i % 50) as f32 * 8.0 + 2.0,
                y: (i / 50) as f32 * 2.5 + 1.0,
                response: ((i * 37) % 101) as f32,
            })
            .collect();
        let mut tree = Quadtree::default();
        let kept = tree.distribute(&points, 400, 100, 100);
        assert!(kept.len() >= 100 && kept.len() < 140, "{}", kept.len());
        let left = kept.iter().filter(|&&k| points[k].x < 200.0).count();
        assert!((left as f64 / kept.len() as f64 - 0.5).abs() < 0.1);
    }
}
