// phd/train/distributed.h — data-parallel training: which micro-batches a process computes
// and how the micro-batch gradients are summed, so that any number of processes gives the
// weights of one process bit for bit.
//
// A step's batch is TrainOptions::micro_batches parts of consecutive samples of the one
// batch every process draws from (seed, step), so a part is the same whichever process
// computes it. Process (rank) r of R computes parts [r M / R, (r + 1) M / R) (contiguous
// blocks in index order; with M < R some ranks compute none). The gradient (and the loss)
// of the step is
//     g = g_0 + g_1 + ... + g_{M-1}   (each part's loss scaled by its share of the batch),
// added element by element in index order, the same additions in the same order in one
// process and in R: the result does not depend
// on R, on the reduction algorithm of the MPI library or on timing.
//
// Over MPI (built with `make MPI=1`, PHD_MPI defined) the sum is a reduce-scatter by hand
// plus an all-gather: the vector is cut into R slices; every rank sends slice q of each of
// its micro-batch gradients to rank q (MPI_Alltoallv), rank q adds its slice of all M in
// index order, and the summed slices are gathered to every rank (MPI_Allgatherv). Never
// MPI_Allreduce, whose order of additions is the library's choice. Every rank then holds
// the same gradient and takes the same optimizer step: the weights never drift apart.
#pragma once

#include <cstddef>
#include <memory>
#include <utility>
#include <vector>

namespace phd {

// The process group of a training run. The base class is one process (no MPI).
class GradientReducer {
 public:
  virtual ~GradientReducer() = default;
  virtual int rank() const { return 0; }
  virtual int ranks() const { return 1; }
  // The micro-batches [first, last) of M this rank computes.
  std::pair<int, int> share(int micro_batches) const;
  // local: this rank's micro-batch vectors (its share, in index order), each n floats.
  // Writes the n floats of (sum over all M micro-batches in index order) * scale to out, on
  // every rank.
  virtual void reduce(int micro_batches, const std::vector<std::vector<float>>& local, size_t n, float scale, float* out);
  // Seconds spent in reduce() so far (over MPI: waiting for the other ranks, the exchange
  // and the sum), and the bytes this rank sent in it.
  double reduce_seconds() const { return seconds_; }
  double reduce_bytes_sent() const { return bytes_sent_; }

 protected:
  double seconds_ = 0, bytes_sent_ = 0;
};

// out[i] = (parts[0][i] + parts[1][i] + ... ) * scale for i in [begin, end), added in the
// order of parts: the one summation both reducers use.
void fold_in_order(const std::vector<const float*>& parts, size_t begin, size_t end, float scale, float* out);

// MPI for the life of a program: MPI_Init_thread (MPI_THREAD_FUNNELED) in the constructor
// and MPI_Finalize in the destructor when built with PHD_MPI; otherwise nothing, and the
// reducer is the one-process one.
class ProcessGroup {
 public:
  ProcessGroup(int* argc, char*** argv);
  ~ProcessGroup();
  ProcessGroup(const ProcessGroup&) = delete;
  ProcessGroup& operator=(const ProcessGroup&) = delete;
  GradientReducer& reducer() { return *reducer_; }
  int rank() const { return reducer_->rank(); }
  int ranks() const { return reducer_->ranks(); }
  // A program that fails on one rank stops all of them (MPI_Abort), so that no rank waits
  // forever in a collective; status 0 or one rank: nothing.
  void abort_if_failed(int status);
  static bool built_with_mpi();

 private:
  std::unique_ptr<GradientReducer> reducer_;
  bool initialized_ = false;
};

}  // namespace phd
