// The compiled core of core/lns.py (the same large neighbourhood search, round for round) and of
// core/scatter.py (the same spread-out paths, pass for pass).
//
// Every step mirrors the Python in core/lns.py (SplitMix64 draws, neighbourhoods, the bounded replanners of
// _lns_search.hpp, the ALNS weights), so that for a round count both return the same plan; only the tables
// differ: flat arrays indexed by t * N + v instead of dicts. Built by setup.py as llm_nar_ros.core._lns_native.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <queue>
#include <tuple>
#include <unordered_map>
#include <unordered_set>
#include <vector>

#include "_lns_search.hpp"

namespace py = pybind11;

namespace {

constexpr double kReaction = 0.01;
constexpr double kMinWeight = 1e-6;
using lns::Clock;
using lns::Grid;
using lns::Reservations;
using lns::SafeIntervalAStar;
using lns::SpaceTimeAStar;
using lns::SplitMix64;

std::vector<int> sample(SplitMix64& rng, std::vector<int> pool, size_t k) {
  k = std::min(k, pool.size());
  for (size_t j = 0; j < k; ++j) {
    size_t r = j + static_cast<size_t>(rng.below(static_cast<int64_t>(pool.size() - j)));
    std::swap(pool[j], pool[r]);
  }
  pool.resize(k);
  return pool;
}

bool contains(const std::vector<int>& v, int x) { return std::find(v.begin(), v.end(), x) != v.end(); }

std::vector<int> fill(std::vector<int> group, int n, size_t k, SplitMix64& rng) {
  if (group.size() > k) group.resize(k);
  std::vector<char> taken(n, 0);
  for (int a : group) taken[a] = 1;
  std::vector<int> pool;
  for (int a = 0; a < n; ++a)
    if (!taken[a]) pool.push_back(a);
  for (int a : sample(rng, pool, k - group.size())) group.push_back(a);
  return group;
}

std::vector<int> all_agents(int n) {
  std::vector<int> v(n);
  for (int i = 0; i < n; ++i) v[i] = i;
  return v;
}

struct Problem {
  Grid grid;
  std::vector<int32_t> goals;
  std::vector<int32_t> dists;  // n * N
  int n = 0;
  const int32_t* dist(int i) const { return dists.data() + static_cast<size_t>(i) * grid.N; }
};

std::vector<int> agent_based(const Problem& P, const std::vector<std::vector<int>>& paths, const Reservations& res,
                             size_t k, SplitMix64& rng, std::unordered_set<int>& tabu) {
  const int n = P.n;
  std::vector<long> delays(n);
  for (int i = 0; i < n; ++i) delays[i] = static_cast<long>(paths[i].size()) - 1 - P.dist(i)[paths[i][0]];
  std::vector<int> late;
  for (int i = 0; i < n; ++i)
    if (delays[i] > 0 && !tabu.count(i)) late.push_back(i);
  if (late.empty()) {
    tabu.clear();
    for (int i = 0; i < n; ++i)
      if (delays[i] > 0) late.push_back(i);
    if (late.empty()) return sample(rng, all_agents(n), k);
  }
  long top = delays[late[0]];
  for (int i : late) top = std::max(top, delays[i]);
  std::vector<int> ties;
  for (int i : late)
    if (delays[i] == top) ties.push_back(i);
  const int worst = ties[rng.below(static_cast<int64_t>(ties.size()))];
  tabu.insert(worst);
  std::vector<int> group{worst};
  const int32_t* d = P.dist(worst);
  int v = paths[worst][0];
  long t = 0;
  std::vector<int> down;
  while (group.size() < k) {
    for (int dt = 0; dt < 2; ++dt) {
      int a = res.get(t + dt, v);
      if (a != -1 && !contains(group, a)) group.push_back(a);
    }
    if (d[v] == 0) {
      int r = res.rest[v].second;
      if (r != -1 && !contains(group, r)) group.push_back(r);
      break;
    }
    down.clear();
    for (int j = P.grid.offsets[v]; j < P.grid.offsets[v + 1]; ++j)
      if (d[P.grid.flat[j]] == d[v] - 1) down.push_back(P.grid.flat[j]);
    v = down[rng.below(static_cast<int64_t>(down.size()))];
    ++t;
  }
  return fill(group, n, k, rng);
}

std::vector<int> map_based(const Problem& P, const Reservations& res, const std::vector<int>& crossings, int rows,
                           size_t k, SplitMix64& rng) {
  const int s = crossings[rng.below(static_cast<int64_t>(crossings.size()))];
  std::vector<int> group, queue{s}, here;
  std::vector<char> seen(P.grid.N, 0);
  seen[s] = 1;
  size_t head = 0;
  while (head < queue.size() && group.size() < k) {
    const int v = queue[head++];
    res.agents_at(v, rows, here);
    for (int a : here)
      if (!contains(group, a)) group.push_back(a);
    for (int j = P.grid.offsets[v]; j < P.grid.offsets[v + 1]; ++j) {
      const int u = P.grid.flat[j];
      if (!seen[u]) {
        seen[u] = 1;
        queue.push_back(u);
      }
    }
  }
  return fill(group, P.n, k, rng);
}

int choose(const double* weights, SplitMix64& rng) {
  double total = 0.0;
  for (int h = 0; h < 3; ++h) total += weights[h];
  const double r = rng.uniform() * total;
  double acc = 0.0;
  for (int h = 0; h < 3; ++h) {
    acc += weights[h];
    if (r < acc) return h;
  }
  return 2;
}

py::dict refine(py::array_t<int32_t, py::array::c_style | py::array::forcecast> offsets,
                py::array_t<int32_t, py::array::c_style | py::array::forcecast> flat,
                py::array_t<int32_t, py::array::c_style | py::array::forcecast> goals,
                py::array_t<int32_t, py::array::c_style | py::array::forcecast> dists,
                std::vector<std::vector<int>> paths, int width_height, uint64_t seed, int k_asked, long max_rounds,
                double seconds, std::vector<bool> enabled, bool sipp) {
  Problem P;
  P.grid.offsets.assign(offsets.data(), offsets.data() + offsets.size());
  P.grid.flat.assign(flat.data(), flat.data() + flat.size());
  P.grid.N = static_cast<int>(offsets.size()) - 1;
  P.goals.assign(goals.data(), goals.data() + goals.size());
  P.dists.assign(dists.data(), dists.data() + dists.size());
  P.n = static_cast<int>(paths.size());
  if (static_cast<size_t>(P.n) * P.grid.N != P.dists.size() || P.goals.size() != static_cast<size_t>(P.n))
    throw std::invalid_argument("dists must be agents x cells and goals one per agent");
  long rounds = 0, improved = 0, failed = 0;
  long chosen[3] = {0, 0, 0}, gains[3] = {0, 0, 0};
  std::vector<std::pair<double, long>> history;
  {
    py::gil_scoped_release release;
    const auto t0 = Clock::now();
    seconds = std::min(std::max(seconds, 0.0), 1e9);  // no limit (inf) would overflow the clock's duration
    const auto deadline = t0 + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
    const int n = P.n, N = P.grid.N;
    SplitMix64 rng{seed};
    Reservations res(N);
    for (int i = 0; i < n; ++i) res.add(i, paths[i]);
    std::vector<int> crossings;
    for (int v = 0; v < N; ++v)
      if (P.grid.degree(v) >= 3) crossings.push_back(v);
    if (crossings.empty())
      for (int v = 0; v < N; ++v)
        if (P.grid.degree(v) > 0) crossings.push_back(v);
    double weights[3];
    for (int h = 0; h < 3; ++h) weights[h] = enabled[h] ? 1.0 : 0.0;
    long soc = 0, bound = 0;
    for (int i = 0; i < n; ++i) {
      soc += static_cast<long>(paths[i].size()) - 1;
      bound += P.dist(i)[paths[i][0]];
    }
    std::unordered_set<int> tabu;
    const size_t k = static_cast<size_t>(std::min(k_asked, n));
    SpaceTimeAStar astar;
    SafeIntervalAStar intervals;
    std::vector<int> path;
    while (soc > bound && n > 1 && !(max_rounds && rounds >= max_rounds) && Clock::now() < deadline) {
      ++rounds;
      const int h = choose(weights, rng);
      ++chosen[h];
      int rows = 0;
      for (const auto& p : paths) rows = std::max(rows, static_cast<int>(p.size()));
      std::vector<int> group = h == 1   ? agent_based(P, paths, res, k, rng, tabu)
                               : h == 2 ? map_based(P, res, crossings, rows, k, rng)
                                        : sample(rng, all_agents(n), k);
      const std::vector<int> order = sample(rng, group, group.size());
      std::vector<std::vector<int>> old(order.size());
      long old_cost = 0;
      for (size_t j = 0; j < order.size(); ++j) {
        old[j] = paths[order[j]];
        old_cost += static_cast<long>(old[j].size()) - 1;
      }
      for (int i : order) res.remove(i, paths[i]);
      const long horizon = rows + 2L * width_height;
      std::vector<long> lbs(order.size());
      long rest_lb = 0, cost = 0;
      for (size_t j = 0; j < order.size(); ++j) {
        lbs[j] = P.dist(order[j])[paths[order[j]][0]];
        rest_lb += lbs[j];
      }
      std::vector<std::vector<int>> fresh;
      for (size_t j = 0; j < order.size(); ++j) {
        const int i = order[j];
        rest_lb -= lbs[j];
        const long limit = old_cost - 1 - cost - rest_lb;
        if (!(sipp ? intervals.run(P.grid, P.dist(i), paths[i][0], P.goals[i], res, horizon, limit, deadline, path)
                   : astar.run(P.grid, P.dist(i), paths[i][0], P.goals[i], res, horizon, limit, deadline, path)))
          break;
        fresh.push_back(path);
        res.add(i, path);
        cost += static_cast<long>(path.size()) - 1;
      }
      long gain = 0;
      if (fresh.size() == order.size()) {
        for (size_t j = 0; j < order.size(); ++j) paths[order[j]] = fresh[j];
        gain = old_cost - cost;
        soc -= gain;
        ++improved;
        ++gains[h];
        const double s = std::chrono::duration<double>(Clock::now() - t0).count();
        history.emplace_back(static_cast<double>(static_cast<long>(s * 1000.0 + 0.5)) / 1000.0, soc);
      } else {
        ++failed;
        for (size_t j = 0; j < fresh.size(); ++j) res.remove(order[j], fresh[j]);
        for (size_t j = 0; j < order.size(); ++j) res.add(order[j], old[j]);
      }
      weights[h] = std::max(kMinWeight, kReaction * static_cast<double>(gain) / static_cast<double>(order.size()) +
                                            (1 - kReaction) * weights[h]);
    }
  }
  py::dict out;
  out["rounds"] = rounds;
  out["improved"] = improved;
  out["failed"] = failed;
  out["history"] = history;
  out["chosen"] = std::vector<long>(chosen, chosen + 3);
  out["gains"] = std::vector<long>(gains, gains + 3);
  out["paths"] = paths;
  return out;
}

// Breadth-first distances from each source cell (core/grid.py: GridMap.distance_list, one row per source):
// ``unreachable`` where no path leads; a source of -1 (a blocked cell) gives a row of ``unreachable``.
py::array_t<int32_t> distance_tables(py::array_t<int32_t, py::array::c_style | py::array::forcecast> offsets,
                                     py::array_t<int32_t, py::array::c_style | py::array::forcecast> flat,
                                     py::array_t<int32_t, py::array::c_style | py::array::forcecast> sources,
                                     int32_t unreachable) {
  const int N = static_cast<int>(offsets.size()) - 1;
  const auto n = static_cast<size_t>(sources.size());
  py::array_t<int32_t> out({n, static_cast<size_t>(N)});
  int32_t* table = out.mutable_data();
  const int32_t* off = offsets.data();
  const int32_t* adj = flat.data();
  const int32_t* src = sources.data();
  {
    py::gil_scoped_release release;
    std::vector<int32_t> queue(N);
    for (size_t k = 0; k < n; ++k) {
      int32_t* d = table + k * N;
      std::fill(d, d + N, unreachable);
      const int s = src[k];
      if (s < 0 || s >= N) continue;  // no such cell: the caller passes -1 for a blocked source
      size_t head = 0, tail = 0;
      queue[tail++] = s;
      d[s] = 0;
      while (head < tail) {
        const int v = queue[head++];
        for (int j = off[v]; j < off[v + 1]; ++j) {
          const int u = adj[j];
          if (d[u] == unreachable) {
            d[u] = d[v] + 1;
            queue[tail++] = u;
          }
        }
      }
    }
  }
  return out;
}

// -- scatter (core/scatter.py): spread-out paths before LaCAM*'s search --------------------------------------

// Who is where when (cell -> agents per time step) and who rests on which goal from when (core/scatter.py).
struct ScatterTable {
  std::vector<std::vector<std::vector<int>>> at;  // cell -> time -> agents
  std::vector<std::vector<std::pair<int, int>>> ends;  // cell -> (arrival, agent)
  explicit ScatterTable(int n_cells) : at(n_cells), ends(n_cells) {}
  const std::vector<int>* here(int v, long t) const {
    const auto& row = at[v];
    return t < static_cast<long>(row.size()) && !row[t].empty() ? &row[t] : nullptr;
  }
  long move_cost(int v, int u, long t) const {
    long cost = 0;
    if (const auto* next = here(u, t + 1)) cost += static_cast<long>(next->size());
    if (const auto* before = here(u, t)) {
      if (const auto* mine = here(v, t + 1)) {
        for (int j : *mine)
          if (std::find(before->begin(), before->end(), j) != before->end()) ++cost;
      }
    }
    for (const auto& e : ends[u])
      if (e.first < t + 1) ++cost;
    return cost;
  }
  long path_cost(const std::vector<int>& path) const {
    long cost = 0;
    for (size_t t = 1; t < path.size(); ++t) cost += move_cost(path[t - 1], path[t], static_cast<long>(t) - 1);
    const auto& row = at[path.back()];
    for (size_t t = path.size(); t < row.size(); ++t) cost += static_cast<long>(row[t].size());
    return cost;
  }
  void add(int agent, const std::vector<int>& path) {
    for (size_t t = 0; t < path.size(); ++t) {
      auto& row = at[path[t]];
      if (row.size() <= t) row.resize(t + 1);
      row[t].push_back(agent);
    }
    ends[path.back()].push_back({static_cast<int>(path.size()) - 1, agent});
  }
  void remove(int agent, const std::vector<int>& path) {
    for (size_t t = 0; t < path.size(); ++t) {
      auto& cell = at[path[t]][t];
      cell.erase(std::find(cell.begin(), cell.end(), agent));
    }
    auto& e = ends[path.back()];
    e.erase(std::find(e.begin(), e.end(), std::make_pair(static_cast<int>(path.size()) - 1, agent)));
  }
};

// The path of fewest collisions (then shortest) within `bound` steps; a cell is settled once (_search).
std::vector<int> scatter_search(const Grid& G, int start, int goal, const int32_t* dist, long bound,
                                const ScatterTable& table, std::vector<int>& parent, std::vector<int>& settled) {
  using Entry = std::tuple<long, long, int, long, int>;  // (collisions, f, cell, g, parent)
  std::priority_queue<Entry, std::vector<Entry>, std::greater<Entry>> heap;
  heap.emplace(0, dist[start], start, 0, -1);
  settled.clear();
  bool found = false;
  while (!heap.empty()) {
    const auto [c, f, v, g, p] = heap.top();
    heap.pop();
    if (parent[v] != -2) continue;
    parent[v] = p;
    settled.push_back(v);
    if (v == goal) {
      found = true;
      break;
    }
    for (int j = G.offsets[v]; j < G.offsets[v + 1]; ++j) {
      const int u = G.flat[j];
      if (u == start || parent[u] != -2 || g + 1 + dist[u] > bound) continue;
      heap.emplace(c + table.move_cost(v, u, g), g + 1 + dist[u], u, g + 1, v);
    }
  }
  std::vector<int> path;
  if (found) {
    for (int v = goal; v != -1; v = parent[v]) path.push_back(v);
    std::reverse(path.begin(), path.end());
  }
  for (int v : settled) parent[v] = -2;
  return path;
}

py::dict scatter(py::array_t<int32_t, py::array::c_style | py::array::forcecast> offsets,
                 py::array_t<int32_t, py::array::c_style | py::array::forcecast> flat,
                 py::array_t<int32_t, py::array::c_style | py::array::forcecast> starts,
                 py::array_t<int32_t, py::array::c_style | py::array::forcecast> goals,
                 py::array_t<int32_t, py::array::c_style | py::array::forcecast> dists, int margin, uint64_t seed,
                 long max_passes, double seconds) {
  Grid G;
  G.offsets.assign(offsets.data(), offsets.data() + offsets.size());
  G.flat.assign(flat.data(), flat.data() + flat.size());
  G.N = static_cast<int>(offsets.size()) - 1;
  const int n = static_cast<int>(starts.size());
  if (goals.size() != n || dists.size() != static_cast<py::ssize_t>(n) * G.N)
    throw std::invalid_argument("goals must be one per agent and dists agents x cells");
  const int32_t* S = starts.data();
  const int32_t* T = goals.data();
  const int32_t* D = dists.data();
  std::vector<std::vector<int>> paths(n);
  std::vector<long> history;
  long total = 0, passes = 0;
  bool complete = true;
  {
    py::gil_scoped_release release;
    seconds = std::min(std::max(seconds, 0.0), 1e9);
    const auto deadline = Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                             std::chrono::duration<double>(seconds));
    SplitMix64 rng{seed};
    ScatterTable table(G.N);
    std::vector<int> parent(G.N, -2), settled;
    while (true) {
      const long before = total;
      ++passes;
      for (int i : sample(rng, all_agents(n), static_cast<size_t>(n))) {
        if (Clock::now() > deadline) {
          complete = false;
          break;
        }
        if (!paths[i].empty()) {
          table.remove(i, paths[i]);
          total -= table.path_cost(paths[i]);
        }
        const int32_t* d = D + static_cast<size_t>(i) * G.N;
        auto path = scatter_search(G, S[i], T[i], d, static_cast<long>(d[S[i]]) + margin, table, parent, settled);
        if (!path.empty()) {
          total += table.path_cost(path);
          table.add(i, path);
        }
        paths[i] = std::move(path);
      }
      history.push_back(total);
      if (!complete || total == 0 || (max_passes && passes >= max_passes) || (passes >= 2 && total >= before)) break;
    }
  }
  py::dict out;
  out["paths"] = paths;
  out["collisions"] = total;
  out["passes"] = passes;
  out["history"] = history;
  out["complete"] = complete;
  return out;
}

// -- PIBT, several times per step (core/lacam.py: LaCAM._generate with a SplitMix64 shuffle) ------------------

// LaCAM3's Monte-Carlo configuration generation: from one configuration, under a node's constraints, PIBT (with
// swap) runs k times on one random stream and the configuration of least f = edge cost + h is kept. Every step
// mirrors LaCAM._generate, _candidates and the swap helpers, so the Python returns the same configuration.
class PIBTGenerator {
 public:
  PIBTGenerator(py::array_t<int32_t, py::array::c_style | py::array::forcecast> offsets,
                py::array_t<int32_t, py::array::c_style | py::array::forcecast> flat,
                py::array_t<int32_t, py::array::c_style | py::array::forcecast> goals,
                py::array_t<int32_t, py::array::c_style | py::array::forcecast> dists,
                std::vector<std::vector<int>> scatter_paths) {
    N_ = static_cast<int>(offsets.size()) - 1;
    n_ = static_cast<int>(goals.size());
    if (dists.size() != static_cast<py::ssize_t>(n_) * N_) throw std::invalid_argument("dists must be agents x cells");
    moves_.resize(N_);
    for (int v = 0; v < N_; ++v) {
      moves_[v].push_back(v);  // stay first, then the grid's action order
      for (int j = offsets.data()[v]; j < offsets.data()[v + 1]; ++j) moves_[v].push_back(flat.data()[j]);
    }
    goals_.assign(goals.data(), goals.data() + n_);
    dists_.assign(dists.data(), dists.data() + dists.size());
    prefer(scatter_paths);
    now_of_.assign(N_, -1);
    next_of_.assign(N_, -1);
  }

  // The paths whose next cells PIBT puts first (none: distance alone), as LaCAM._candidates' self.scatter.
  void prefer(const std::vector<std::vector<int>>& paths) {
    next_.assign(n_, {});
    for (int i = 0; i < n_ && i < static_cast<int>(paths.size()); ++i)
      for (size_t t = 0; t + 1 < paths[i].size(); ++t) next_[i][paths[i][t]] = paths[i][t + 1];
  }

  py::object best(const std::vector<int>& q_from, const std::vector<int>& who, const std::vector<int>& where,
                  const std::vector<int>& order, uint64_t seed, int k) {
    std::vector<int> best_q;
    {
      py::gil_scoped_release release;
      SplitMix64 rng{seed};
      long best_f = -1;
      for (int i = 0; i < n_; ++i) now_of_[q_from[i]] = i;
      for (int run = 0; run < k; ++run) {
        std::vector<int> q_to;
        if (generate(q_from, who, where, order, rng, q_to)) {
          long f = 0;
          for (int i = 0; i < n_; ++i) {
            f += dist(i)[q_to[i]];
            if (!(q_from[i] == goals_[i] && q_to[i] == goals_[i])) ++f;
          }
          if (best_f < 0 || f < best_f) best_f = f, best_q = q_to;
        }
      }
      for (int i = 0; i < n_; ++i) now_of_[q_from[i]] = -1;
    }
    if (best_q.empty()) return py::none();
    return py::cast(best_q);
  }

 private:
  int N_ = 0, n_ = 0;
  std::vector<std::vector<int>> moves_;
  std::vector<int32_t> goals_, dists_;
  std::vector<std::unordered_map<int, int>> next_;
  std::vector<int> now_of_, next_of_, touched_;
  const int32_t* dist(int i) const { return dists_.data() + static_cast<size_t>(i) * N_; }
  int now(int v) const { return now_of_[v]; }

  std::vector<int> candidates(int i, int v, SplitMix64& rng) const {
    std::vector<int> c = moves_[v];
    for (size_t j = 0; j < c.size(); ++j) std::swap(c[j], c[j + rng.below(static_cast<int64_t>(c.size() - j))]);
    const int32_t* d = dist(i);
    std::stable_sort(c.begin(), c.end(), [d](int a, int b) { return d[a] < d[b]; });
    const auto it = next_[i].find(v);
    if (it != next_[i].end() && it->second != c[0]) {
      const auto pos = std::find(c.begin(), c.end(), it->second);
      if (pos != c.end()) {
        c.erase(pos);
        c.insert(c.begin(), it->second);
      }
    }
    return c;
  }

  std::pair<int, int> escapes(int v, int v_from) const {
    int count = 0, nxt = -1;
    for (size_t j = 1; j < moves_[v].size(); ++j) {
      const int u = moves_[v][j];
      const int a = now(u);
      if (u == v_from || (moves_[u].size() == 2 && a >= 0 && goals_[a] == u)) continue;
      ++count, nxt = u;
    }
    return {count, nxt};
  }
  bool swap_required(int pusher, int puller, int v_pusher, int v_puller) const {
    const int32_t *d_push = dist(pusher), *d_pull = dist(puller);
    while (d_push[v_puller] < d_push[v_pusher]) {
      const auto [count, nxt] = escapes(v_puller, v_pusher);
      if (count >= 2) return false;
      if (count == 0) break;
      v_pusher = v_puller, v_puller = nxt;
    }
    return d_pull[v_pusher] < d_pull[v_puller] && (d_push[v_pusher] == 0 || d_push[v_puller] < d_push[v_pusher]);
  }
  bool swap_possible(int v_pusher, int v_puller) const {
    const int origin = v_pusher;
    while (v_puller != origin) {
      const auto [count, nxt] = escapes(v_puller, v_pusher);
      if (count >= 2) return true;
      if (count == 0) return false;
      v_pusher = v_puller, v_puller = nxt;
    }
    return false;
  }
  int swapper(int i, int best, const std::vector<int>& q_from, const std::vector<int>& q_to) const {
    const int here = q_from[i];
    if (best == here) return -1;
    const int j = now(best);
    if (j >= 0 && q_to[j] < 0 && swap_required(i, j, here, best) && swap_possible(best, here)) return j;
    for (size_t m = 1; m < moves_[here].size(); ++m) {
      const int k = now(moves_[here][m]);
      if (k < 0 || best == q_from[k]) continue;
      if (swap_required(k, i, here, best) && swap_possible(best, here)) return k;
    }
    return -1;
  }
  void claim(int v, int agent) {
    if (next_of_[v] < 0) touched_.push_back(v);
    next_of_[v] = agent;
  }
  bool pibt(int i, const std::vector<int>& q_from, std::vector<int>& q_to, SplitMix64& rng) {
    const int here = q_from[i];
    std::vector<int> cands = candidates(i, here, rng);
    const int swap_with = swapper(i, cands[0], q_from, q_to);
    if (swap_with >= 0) std::reverse(cands.begin(), cands.end());
    for (size_t k_th = 0; k_th < cands.size(); ++k_th) {
      const int u = cands[k_th];
      if (next_of_[u] >= 0) continue;
      const int k = now(u);
      if (k >= 0 && k != i && q_to[k] == here) continue;
      q_to[i] = u;
      claim(u, i);
      if (k >= 0 && k != i && q_to[k] < 0 && !pibt(k, q_from, q_to, rng)) continue;
      if (k_th == 0 && swap_with >= 0 && q_to[swap_with] < 0 && next_of_[here] < 0) {
        q_to[swap_with] = here;
        claim(here, swap_with);
      }
      return true;
    }
    q_to[i] = here;
    claim(here, i);
    return false;
  }
  bool generate(const std::vector<int>& q_from, const std::vector<int>& who, const std::vector<int>& where,
                const std::vector<int>& order, SplitMix64& rng, std::vector<int>& q_to) {
    q_to.assign(n_, -1);
    bool ok = true;
    for (size_t c = 0; c < who.size() && ok; ++c) {
      const int i = who[c], v = where[c];
      if (next_of_[v] >= 0) {
        ok = false;
        break;
      }
      const int j = now(v);
      if (j >= 0 && j != i && q_to[j] == q_from[i]) {
        ok = false;
        break;
      }
      q_to[i] = v;
      claim(v, i);
    }
    if (ok)
      for (int i : order)
        if (q_to[i] < 0 && !pibt(i, q_from, q_to, rng)) {
          ok = false;
          break;
        }
    for (int v : touched_) next_of_[v] = -1;
    touched_.clear();
    return ok;
  }
};

}  // namespace

PYBIND11_MODULE(_lns_native, m) {
  m.doc() = "The compiled core of llm_nar_ros.core.lns and core.scatter (same rounds, same plans, flat tables).";
  m.def("refine", &refine, "Rounds of LNS on a plan; see llm_nar_ros.core.lns.refine.");
  m.def("scatter", &scatter, "Spread-out paths before LaCAM*'s search; see llm_nar_ros.core.scatter.scatter.");
  py::class_<PIBTGenerator>(m, "PIBTGenerator", "PIBT k times per step, the least f kept; see core/lacam.py.")
      .def(py::init<py::array_t<int32_t, py::array::c_style | py::array::forcecast>,
                    py::array_t<int32_t, py::array::c_style | py::array::forcecast>,
                    py::array_t<int32_t, py::array::c_style | py::array::forcecast>,
                    py::array_t<int32_t, py::array::c_style | py::array::forcecast>, std::vector<std::vector<int>>>())
      .def("best", &PIBTGenerator::best)
      .def("prefer", &PIBTGenerator::prefer);
  m.def("distance_tables", &distance_tables, "Breadth-first distances from each source; see GridMap.distance_lists.");
}
