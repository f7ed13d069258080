#include "phd/train/distributed.h"

#include <chrono>
#include <climits>
#include <stdexcept>
#include <string>

#include "nn/parallel.h"

#ifdef PHD_MPI
#include <mpi.h>
#endif

namespace phd {

std::pair<int, int> GradientReducer::share(int micro_batches) const {
  const long m = micro_batches, r = rank(), R = ranks();
  return {int(r * m / R), int((r + 1) * m / R)};
}

void fold_in_order(const std::vector<const float*>& parts, size_t begin, size_t end, float scale, float* out) {
  if (parts.empty()) throw std::invalid_argument("fold_in_order: no parts");
  nn::parallel_for(
      int64_t(end - begin),
      [&](int64_t k) {
        const size_t i = begin + size_t(k);
        float s = parts[0][i];
        for (size_t p = 1; p < parts.size(); ++p) s += parts[p][i];
        out[i] = s * scale;
      },
      1 << 14);
}

void GradientReducer::reduce(int micro_batches, const std::vector<std::vector<float>>& local, size_t n, float scale, float* out) {
  if (int(local.size()) != micro_batches) throw std::invalid_argument("GradientReducer: one process computes every micro-batch");
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<const float*> parts;
  for (const std::vector<float>& v : local) parts.push_back(v.data());
  fold_in_order(parts, 0, n, scale, out);
  seconds_ += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

#ifdef PHD_MPI
namespace {

void check(int rc, const char* what) {
  if (rc != MPI_SUCCESS) throw std::runtime_error(std::string("MPI: ") + what + " failed (error " + std::to_string(rc) + ")");
}

class MpiReducer : public GradientReducer {
 public:
  MpiReducer() {
    check(MPI_Comm_rank(MPI_COMM_WORLD, &rank_), "MPI_Comm_rank");
    check(MPI_Comm_size(MPI_COMM_WORLD, &ranks_), "MPI_Comm_size");
  }
  int rank() const override { return rank_; }
  int ranks() const override { return ranks_; }

  void reduce(int micro_batches, const std::vector<std::vector<float>>& local, size_t n, float scale, float* out) override {
    const auto t0 = std::chrono::steady_clock::now();
    const int R = ranks_;
    const size_t nr = size_t(R);
    const auto slice_begin = [&](int q) { return size_t((unsigned long long)q * n / (unsigned long long)R); };
    const auto count_of = [&](int q) { return slice_begin(q + 1) - slice_begin(q); };
    const auto share_of = [&](int p) { return int(((long)p + 1) * micro_batches / R - (long)p * micro_batches / R); };
    if (int(local.size()) != share_of(rank_)) throw std::invalid_argument("MpiReducer: the local micro-batches are not this rank's share");
    if (n * size_t(micro_batches) > size_t(INT_MAX)) throw std::invalid_argument("MpiReducer: gradient too large for int counts");
    // Send: for each rank q, slice q of every local micro-batch, in index order.
    std::vector<int> scount(nr), sdispl(nr), rcount(nr), rdispl(nr);
    std::vector<float> send(local.size() * n);
    size_t at = 0;
    for (int q = 0; q < R; ++q) {
      sdispl[size_t(q)] = int(at);
      for (const std::vector<float>& g : local)
        for (size_t i = slice_begin(q); i < slice_begin(q + 1); ++i) send[at++] = g[i];
      scount[size_t(q)] = int(at) - sdispl[size_t(q)];
    }
    // Receive: my slice of every micro-batch; ranks hold contiguous blocks, so the buffer is
    // in micro-batch index order.
    const size_t mine = count_of(rank_);
    at = 0;
    for (int p = 0; p < R; ++p) {
      rdispl[size_t(p)] = int(at);
      rcount[size_t(p)] = int(size_t(share_of(p)) * mine);
      at += size_t(rcount[size_t(p)]);
    }
    std::vector<float> recv(at);
    check(MPI_Alltoallv(send.data(), scount.data(), sdispl.data(), MPI_FLOAT, recv.data(), rcount.data(), rdispl.data(), MPI_FLOAT,
                        MPI_COMM_WORLD),
          "MPI_Alltoallv");
    std::vector<const float*> parts;
    for (int m = 0; m < micro_batches; ++m) parts.push_back(recv.data() + size_t(m) * mine);
    std::vector<float> summed(mine);
    if (mine > 0) fold_in_order(parts, 0, mine, scale, summed.data());
    std::vector<int> gcount(nr), gdispl(nr);
    for (int q = 0; q < R; ++q) {
      gcount[size_t(q)] = int(count_of(q));
      gdispl[size_t(q)] = int(slice_begin(q));
    }
    check(MPI_Allgatherv(summed.data(), int(mine), MPI_FLOAT, out, gcount.data(), gdispl.data(), MPI_FLOAT, MPI_COMM_WORLD),
          "MPI_Allgatherv");
    seconds_ += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    bytes_sent_ += 4.0 * double(at_sent(scount) - size_t(scount[size_t(rank_)]) + size_t(R - 1) * mine);
  }

  static size_t at_sent(const std::vector<int>& counts) {
    size_t s = 0;
    for (int c : counts) s += size_t(c);
    return s;
  }

 private:
  int rank_ = 0, ranks_ = 1;
};

}  // namespace

ProcessGroup::ProcessGroup(int* argc, char*** argv) {
  int provided = 0;
  check(MPI_Init_thread(argc, argv, MPI_THREAD_FUNNELED, &provided), "MPI_Init_thread");
  initialized_ = true;
  reducer_ = std::make_unique<MpiReducer>();
}

ProcessGroup::~ProcessGroup() {
  if (initialized_) MPI_Finalize();
}

void ProcessGroup::abort_if_failed(int status) {
  if (status != 0 && ranks() > 1) MPI_Abort(MPI_COMM_WORLD, status);
}

bool ProcessGroup::built_with_mpi() { return true; }

#else

ProcessGroup::ProcessGroup(int*, char***) : reducer_(std::make_unique<GradientReducer>()) {}
ProcessGroup::~ProcessGroup() = default;
void ProcessGroup::abort_if_failed(int) {}
bool ProcessGroup::built_with_mpi() { return false; }

#endif

}  // namespace phd
