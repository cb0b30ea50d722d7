// The tables and single-agent searches of the compiled LNS core (core/_lns_native.cpp), one for one with
// core/lns.py: the shared random stream, the reservation table, and the two replanners an LNS round may use,
// space-time A* over (t, v) and SIPP over (v, safe interval). Both break every tie as the Python does.
#pragma once

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <queue>
#include <tuple>
#include <utility>
#include <vector>

namespace lns {

using Clock = std::chrono::steady_clock;
constexpr long kBudget = 200000;
constexpr long kForever = 1L << 40;  // the end of a safe interval that never closes (core/lns.py: FOREVER)

struct SplitMix64 {
  uint64_t state;
  uint64_t next() {
    state += 0x9E3779B97F4A7C15ULL;
    uint64_t z = state;
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
  }
  int64_t below(int64_t n) { return static_cast<int64_t>(next() % static_cast<uint64_t>(n)); }
  double uniform() { return static_cast<double>(next() >> 11) * (1.0 / 9007199254740992.0); }
};

struct Grid {
  std::vector<int32_t> offsets, flat;  // CSR adjacency in the grid's action order
  int N = 0;
  int degree(int v) const { return offsets[v + 1] - offsets[v]; }
};

using Interval = std::pair<long, long>;  // [first, last] time steps a cell is free

// Where every planned agent is at each time step, and who rests on which goal (core/lns.py: _Reservations);
// per cell the sorted times someone stands there, from which its safe intervals follow (cached per cell until
// the cell's reservations change).
struct Reservations {
  int N;
  std::vector<int32_t> at;                       // rows * N, -1: nobody
  std::vector<std::pair<int, int>> rest;         // goal cell -> (time from which the agent rests, agent)
  std::vector<std::vector<int32_t>> occupied;    // cell -> sorted times someone stands there
  std::vector<uint32_t> version, cached_version;
  mutable std::vector<std::vector<Interval>> cache;
  explicit Reservations(int n_cells)
      : N(n_cells), rest(n_cells, {0, -1}), occupied(n_cells), version(n_cells, 1), cached_version(n_cells, 0),
        cache(n_cells) {}
  int rows() const { return static_cast<int>(at.size() / N); }
  int get(long t, int v) const {
    if (t < 0 || t >= rows()) return -1;
    return at[t * N + v];
  }
  void add(int agent, const std::vector<int>& path) {
    if (static_cast<int>(path.size()) > rows()) at.resize(path.size() * N, -1);
    for (size_t t = 0; t < path.size(); ++t) {
      const int v = path[t];
      at[t * N + v] = agent;
      auto& times = occupied[v];
      times.insert(std::lower_bound(times.begin(), times.end(), static_cast<int32_t>(t)), static_cast<int32_t>(t));
      ++version[v];
    }
    rest[path.back()] = {static_cast<int>(path.size()) - 1, agent};
    ++version[path.back()];
  }
  void remove(int agent, const std::vector<int>& path) {
    for (size_t t = 0; t < path.size(); ++t) {
      const int v = path[t];
      if (at[t * N + v] != agent) continue;
      at[t * N + v] = -1;
      auto& times = occupied[v];
      times.erase(std::lower_bound(times.begin(), times.end(), static_cast<int32_t>(t)));
      ++version[v];
    }
    if (rest[path.back()].second == agent) rest[path.back()] = {0, -1};
    ++version[path.back()];
  }
  bool free(int u, int v, long t) const {
    if (get(t, v) != -1) return false;
    const auto& r = rest[v];
    if (r.second != -1 && r.first <= t) return false;
    if (u == v) return true;
    int a = get(t, u);  // someone arriving on u at t from v: a swap
    return a == -1 || get(t - 1, v) != a;
  }
  int last_visit(int v, long horizon) const {
    for (long t = horizon; t >= 0; --t)
      if (get(t, v) != -1) return static_cast<int>(t);
    return -1;
  }
  void agents_at(int v, int rows_, std::vector<int>& out) const {
    out.clear();
    for (int t = 0; t < rows_; ++t) {
      int a = get(t, v);
      if (a != -1 && std::find(out.begin(), out.end(), a) == out.end()) out.push_back(a);
    }
    int r = rest[v].second;
    if (r != -1 && std::find(out.begin(), out.end(), r) == out.end()) out.push_back(r);
  }
  // The maximal runs of time steps in which v is free, in time order; the last ends at kForever unless someone
  // rests on v (then v is never free from that agent's rest on).
  const std::vector<Interval>& intervals(int v) const {
    auto& out = cache[v];
    if (cached_version[v] == version[v]) return out;
    const_cast<Reservations*>(this)->cached_version[v] = version[v];
    out.clear();
    const long cap = rest[v].second != -1 ? rest[v].first - 1 : kForever;
    long first = 0;
    for (int32_t t : occupied[v]) {
      if (t > first && first <= cap) out.emplace_back(first, std::min<long>(t - 1, cap));
      first = t + 1;
    }
    if (first <= cap) out.emplace_back(first, cap);
    return out;
  }
};

// Space-time A* (core/lns.py: space_time_astar); parent cells per (t, v), valid where stamp == search id.
struct SpaceTimeAStar {
  std::vector<int32_t> parent, stamp;
  int32_t search = 0;

  bool run(const Grid& g, const int32_t* dist, int start, int goal, const Reservations& res, long horizon,
           long bound, Clock::time_point deadline, std::vector<int>& path) {
    const int N = g.N;
    if (!res.free(start, start, 0)) return false;
    const long after = res.last_visit(goal, horizon) + 1;
    if (std::max<long>(after, dist[start]) > bound) return false;
    horizon = std::min(horizon, bound);
    const size_t need = static_cast<size_t>(horizon + 2) * N;
    if (stamp.size() < need) {
      stamp.resize(need, 0);
      parent.resize(need, -1);
    }
    ++search;
    using Entry = std::tuple<long, long, int>;  // (f, -t, v): the same order as Python's heap
    std::priority_queue<Entry, std::vector<Entry>, std::greater<Entry>> open;
    open.emplace(std::max<long>(dist[start], after), 0, start);
    stamp[start] = search;
    parent[start] = -1;
    long expanded = 0;
    while (!open.empty()) {
      auto [f, neg_t, v] = open.top();
      (void)f;
      open.pop();
      const long t = -neg_t;
      if (v == goal && t >= after) {
        path.assign(t + 1, 0);
        int cell = v;
        for (long s = t; s >= 0; --s) {
          path[s] = cell;
          cell = parent[s * N + cell];
        }
        return true;
      }
      ++expanded;
      if (expanded > kBudget) return false;
      if ((expanded & 1023) == 0 && Clock::now() > deadline) return false;
      if (t >= horizon) continue;
      for (int j = -1; j < g.degree(v); ++j) {
        const int u = j < 0 ? v : g.flat[g.offsets[v] + j];
        const long nf = std::max<long>(t + 1 + dist[u], after);
        if (nf > bound) continue;
        const size_t nkey = static_cast<size_t>(t + 1) * N + u;
        if (stamp[nkey] == search || !res.free(v, u, t + 1)) continue;
        stamp[nkey] = search;
        parent[nkey] = v;
        open.emplace(nf, -(t + 1), u);
      }
    }
    return false;
  }
};

// SIPP (Phillips & Likhachev 2011; core/lns.py: safe_interval_astar): A* over (cell, safe interval) with the
// earliest arrival in each, so waiting costs no expansions; the goal is reached in its last, open interval.
struct SafeIntervalAStar {
  std::vector<int32_t> base, base_stamp;       // cell -> index of its first node in this search's pool
  std::vector<long> arrival;                   // node -> earliest arrival found
  std::vector<int32_t> parent, cell;
  int32_t search = 0;

  int node(const Reservations& res, int v) {  // the node of v's first interval; v's others follow it
    if (base_stamp[v] != search) {
      base_stamp[v] = search;
      base[v] = static_cast<int32_t>(arrival.size());
      const size_t m = res.intervals(v).size();
      arrival.insert(arrival.end(), m, kForever);
      parent.insert(parent.end(), m, -1);
      cell.insert(cell.end(), m, v);
    }
    return base[v];
  }

  bool run(const Grid& g, const int32_t* dist, int start, int goal, const Reservations& res, long horizon,
           long bound, Clock::time_point deadline, std::vector<int>& path) {
    if (!res.free(start, start, 0)) return false;
    const long after = res.last_visit(goal, horizon) + 1;
    if (std::max<long>(after, dist[start]) > bound) return false;
    horizon = std::min(horizon, bound);
    if (base.size() < static_cast<size_t>(g.N)) {
      base.assign(g.N, 0);
      base_stamp.assign(g.N, 0);
    }
    ++search;
    arrival.clear();
    parent.clear();
    cell.clear();
    using Entry = std::tuple<long, long, long, int, int>;  // (f, distance, arrival, v, interval): as Python
    std::priority_queue<Entry, std::vector<Entry>, std::greater<Entry>> open;
    arrival[node(res, start)] = 0;  // free at 0, so its first interval holds 0
    // Ordered by f as SpaceTimeAStar, ties to the node nearer the goal, then the earlier arrival; a node reached
    // earlier after its expansion is opened again (core/lns.py says why the first goal expanded is the cheapest).
    open.emplace(std::max<long>(dist[start], after), dist[start], 0, start, 0);
    long expanded = 0;
    while (!open.empty()) {
      const auto [f, h, t, v, k] = open.top();
      (void)f;
      (void)h;
      open.pop();
      const int id = base[v] + k;
      if (arrival[id] != t) continue;  // a stale entry: reached earlier since
      const Interval here = res.intervals(v)[k];
      if (v == goal && here.second == kForever) {
        path.assign(t + 1, 0);
        for (int x = id; x != -1; x = parent[x]) {
          const int p = parent[x];
          path[arrival[x]] = cell[x];
          if (p != -1)
            for (long s = arrival[p]; s < arrival[x]; ++s) path[s] = cell[p];  // waiting in p's interval
        }
        return true;
      }
      ++expanded;
      if (expanded > kBudget) return false;
      if ((expanded & 1023) == 0 && Clock::now() > deadline) return false;
      const long latest = here.second == kForever ? kForever : here.second + 1;  // last arrival leaving v in time
      for (int j = 0; j < g.degree(v); ++j) {
        const int u = g.flat[g.offsets[v] + j];
        const int first = node(res, u);
        const auto& spans = res.intervals(u);
        // The first interval still open at t + 1 (the earlier ones all close before it).
        const size_t from = std::partition_point(spans.begin(), spans.end(),
                                                 [t](const Interval& s) { return s.second < t + 1; }) - spans.begin();
        for (size_t kk = from; kk < spans.size(); ++kk) {
          const long when = std::max(t + 1, spans[kk].first);
          if (when > latest || when > horizon) break;
          const long nf = std::max<long>(when + dist[u], after);
          if (nf > bound) break;  // later intervals only arrive later
          if (!res.free(v, u, when)) continue;  // a swap: only where v is taken at ``when`` (when == latest)
          const int nid = first + static_cast<int>(kk);
          if (when >= arrival[nid]) continue;
          arrival[nid] = when;
          parent[nid] = id;
          open.emplace(nf, dist[u], when, u, static_cast<int>(kk));
        }
      }
    }
    return false;
  }
};

}  // namespace lns
