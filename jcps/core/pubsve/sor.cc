// PUBSVE's projected SOR coordinate loops as XLA FFI handlers for the CPU.
//
// The loops of jcps.pubsve._sor_xla, step for step and in the same float
// operations, so that both give the same λ: a full sweep over all n coordinates,
// and the active-set sweeps with their gather of the first support vectors into a
// block and their scatter back. Everything else (Q, Qλ = Q @ λ, the rounds'
// stopping rule) stays in XLA.
// Leading dimensions are a batch (vmap, "broadcast_all"): each batch element is one
// independent problem; they are shared out over the calling thread and XLA's
// intra-op pool.
//
// One coordinate step on λ_i (ω the relaxation, d = diag Q, m the mask):
//     new = max(0, λ_i − ω ((Qλ)_i − r_i) / d_i),  new = m_i ? new : 0,
//     δ = new − λ_i,  λ_i = new,  Qλ += δ Q_i,  change = max(change, |δ|).
// max() is XLA's: a NaN operand is returned as it is, max(+0, −0) is +0. Qλ += δ Q_i
// is one fused multiply-add per element, as XLA's CPU backend emits it (it contracts
// the product and the sum); the rest is rounded operation by operation (compiled with
// -ffp-contract=off).

#include <algorithm>
#include <atomic>
#include <cmath>
#include <condition_variable>
#include <cstdint>
#include <cstring>
#include <limits>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#if defined(__SSE__)
#include <xmmintrin.h>
#endif

#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

template <typename T>
inline T xla_max(T a, T b) {  // XLA's maximum: NaN operands pass through; +0 over −0
  if (std::isnan(a)) return a;
  if (std::isnan(b)) return b;
  if (a == b) return std::signbit(a) ? b : a;
  return a > b ? a : b;
}

template <typename T>
inline void step(int64_t i, int64_t n, const T* __restrict Q, const T* __restrict rs,
                 const T* __restrict diag, const bool* __restrict mask, T omega, T* __restrict lam,
                 T* __restrict Qlam, T* __restrict change) {
  T nv = xla_max(T(0), lam[i] - omega * (Qlam[i] - rs[i]) / diag[i]);
  if (!mask[i]) nv = T(0);
  const T delta = nv - lam[i];
  lam[i] = nv;
  const T* row = Q + i * n;
  for (int64_t j = 0; j < n; ++j) Qlam[j] = std::fma(delta, row[j], Qlam[j]);
  *change = xla_max(*change, std::fabs(delta));
}

// XLA's CPU runtime flushes subnormal floats to zero (FTZ and DAZ); so do these
// loops, for the same results (and because subnormal arithmetic is ~100x slower).
class FlushDenormals {
 public:
#if defined(__SSE__)
  FlushDenormals() : saved_(_mm_getcsr()) { _mm_setcsr(saved_ | 0x8040); }
  ~FlushDenormals() { _mm_setcsr(saved_); }

 private:
  unsigned int saved_;
#endif
};

// Runs body(b) for b in [0, batch): on the calling thread and on XLA's intra-op pool.
// The caller takes items as well and waits only for items that a pool task took, so
// the call finishes even where no pool thread is free; a task that starts late finds
// no item left and touches nothing but the shared counters it owns a reference to.
template <typename F>
void ParallelFor(ffi::ThreadPool& pool, int64_t batch, F body) {
  struct Shared {
    std::atomic<int64_t> next{0}, done{0};
    std::mutex mu;
    std::condition_variable cv;
  };
  auto shared = std::make_shared<Shared>();
  auto work = [shared, batch, &body]() {
    FlushDenormals ftz;
    for (int64_t b; (b = shared->next.fetch_add(1)) < batch;) {
      body(b);
      if (shared->done.fetch_add(1) + 1 == batch) {
        std::lock_guard<std::mutex> lock(shared->mu);
        shared->cv.notify_all();
      }
    }
  };
  const int64_t helpers = std::min<int64_t>(pool.num_threads(), batch - 1);
  for (int64_t t = 0; t < helpers; ++t) pool.Schedule([shared, work]() mutable { work(); });
  work();
  std::unique_lock<std::mutex> lock(shared->mu);
  shared->cv.wait(lock, [&] { return shared->done.load() == batch; });
}

// The batch (from the per-problem scalar ω) and n, or an error naming the operand
// whose size is not batch × n (vectors) or batch × n × n (Q).
template <typename Vec, typename Mat>
std::optional<ffi::Error> Shapes(const char* name, const Mat& Q, const Vec& rs, int64_t batch,
                                 std::initializer_list<std::pair<const char*, size_t>> vectors,
                                 std::initializer_list<std::pair<const char*, size_t>> scalars,
                                 int64_t* n) {
  auto fail = [&](const char* what, const char* want) {
    return ffi::Error::InvalidArgument(std::string(name) + ": " + what + " must hold " + want +
                                       " (batch " + std::to_string(batch) +
                                       " from omega's size, n " + std::to_string(*n) + ")");
  };
  if (rs.dimensions().size() == 0) return fail("rs", "one vector of n per problem (rank >= 1)");
  *n = rs.dimensions().back();
  for (auto [what, count] : vectors)
    if (count != static_cast<size_t>(batch * *n)) return fail(what, "batch x n elements");
  for (auto [what, count] : scalars)
    if (count != static_cast<size_t>(batch)) return fail(what, "one value per problem");
  if (Q.element_count() != static_cast<size_t>(batch * *n * *n))
    return fail("Q", "batch x n x n elements");
  return std::nullopt;
}

// Full sweep: (Q, rs, diag, mask, lam, Qlam, omega) -> (lam, Qlam, change).
template <ffi::DataType D>
ffi::Error FullSweep(ffi::ThreadPool pool, ffi::Buffer<D> Q, ffi::Buffer<D> rs,
                     ffi::Buffer<D> diag, ffi::Buffer<ffi::PRED> mask, ffi::Buffer<D> lam0,
                     ffi::Buffer<D> Qlam0, ffi::Buffer<D> omega, ffi::ResultBuffer<D> lam,
                     ffi::ResultBuffer<D> Qlam, ffi::ResultBuffer<D> change) {
  using T = ffi::NativeType<D>;
  const int64_t batch = omega.element_count();
  int64_t n = 0;
  if (auto err = Shapes("sor_full_sweep", Q, rs, batch,
                        {{"rs", rs.element_count()}, {"diag", diag.element_count()},
                         {"mask", mask.element_count()}, {"lam", lam0.element_count()},
                         {"Qlam", Qlam0.element_count()}},
                        {{"omega", omega.element_count()}}, &n))
    return *err;
  ParallelFor(pool, batch, [&](int64_t b) {
    T* lb = lam->typed_data() + b * n;
    T* qb = Qlam->typed_data() + b * n;
    std::memcpy(lb, lam0.typed_data() + b * n, n * sizeof(T));
    std::memcpy(qb, Qlam0.typed_data() + b * n, n * sizeof(T));
    T c = T(0);
    const T* Qb = Q.typed_data() + b * n * n;
    const T w = omega.typed_data()[b];
    for (int64_t i = 0; i < n; ++i)
      step(i, n, Qb, rs.typed_data() + b * n, diag.typed_data() + b * n,
           mask.typed_data() + b * n, w, lb, qb, &c);
    change->typed_data()[b] = c;
  });
  return ffi::Error::Success();
}

// Active-set sweeps: (Q, rs, diag, lam, Qlam, omega, tol_abs; max_sweeps, active_size)
// -> lam. The first active_size support vectors (λ_i > 0, by index) are gathered into
// a block (Q's rows and columns, rs, diag, λ, Qλ), swept while fewer than max_sweeps
// sweeps were made and the last one changed λ by more than tol_abs, and scattered back.
template <ffi::DataType D>
ffi::Error ActiveSweeps(ffi::ThreadPool pool, ffi::Buffer<D> Q, ffi::Buffer<D> rs,
                        ffi::Buffer<D> diag, ffi::Buffer<D> lam0, ffi::Buffer<D> Qlam,
                        ffi::Buffer<D> omega, ffi::Buffer<D> tol_abs, int64_t max_sweeps,
                        int64_t active_size, ffi::ResultBuffer<D> lam) {
  using T = ffi::NativeType<D>;
  const int64_t batch = omega.element_count();
  int64_t n = 0;
  if (auto err = Shapes("sor_active_sweeps", Q, rs, batch,
                        {{"rs", rs.element_count()}, {"diag", diag.element_count()},
                         {"lam", lam0.element_count()}, {"Qlam", Qlam.element_count()}},
                        {{"omega", omega.element_count()}, {"tol_abs", tol_abs.element_count()}},
                        &n))
    return *err;
  if (active_size < 1) return ffi::Error::InvalidArgument("sor_active_sweeps: active_size < 1");
  const int64_t A = std::min(active_size, n);
  ParallelFor(pool, batch, [&](int64_t b) {
    T* lb = lam->typed_data() + b * n;
    std::memcpy(lb, lam0.typed_data() + b * n, n * sizeof(T));
    const T* Qb = Q.typed_data() + b * n * n;
    const T* rb = rs.typed_data() + b * n;
    const T* db = diag.typed_data() + b * n;
    const T* qlb = Qlam.typed_data() + b * n;
    std::vector<int64_t> idx(A);
    int64_t na = 0;
    for (int64_t i = 0; i < n && na < A; ++i)
      if (lb[i] > T(0)) idx[na++] = i;
    std::vector<T> Qa(A * A, T(0)), ra(A, T(0)), da(A, T(1)), la(A, T(0)), qa(A, T(0));
    std::unique_ptr<bool[]> valid(new bool[A]());
    for (int64_t a = 0; a < na; ++a) {
      for (int64_t c = 0; c < na; ++c) Qa[a * A + c] = Qb[idx[a] * n + idx[c]];
      ra[a] = rb[idx[a]];
      da[a] = db[idx[a]];
      la[a] = lb[idx[a]];
      qa[a] = qlb[idx[a]];
      valid[a] = true;
    }
    const T w = omega.typed_data()[b];
    const T tol = tol_abs.typed_data()[b];
    T c = std::numeric_limits<T>::infinity();
    for (int64_t j = 0; j < max_sweeps && c > tol; ++j) {
      c = T(0);
      for (int64_t i = 0; i < na; ++i)
        step(i, A, Qa.data(), ra.data(), da.data(), valid.get(), w, la.data(), qa.data(), &c);
    }
    for (int64_t a = 0; a < na; ++a) lb[idx[a]] = la[a];
  });
  return ffi::Error::Success();
}

}  // namespace

#define JCPS_FULL(name, D)                                  \
  XLA_FFI_DEFINE_HANDLER_SYMBOL(name, FullSweep<D>,         \
                                ffi::Ffi::Bind()            \
                                    .Ctx<ffi::ThreadPool>() \
                                    .Arg<ffi::Buffer<D>>()  \
                                    .Arg<ffi::Buffer<D>>()  \
                                    .Arg<ffi::Buffer<D>>()  \
                                    .Arg<ffi::Buffer<ffi::PRED>>() \
                                    .Arg<ffi::Buffer<D>>()  \
                                    .Arg<ffi::Buffer<D>>()  \
                                    .Arg<ffi::Buffer<D>>()  \
                                    .Ret<ffi::Buffer<D>>()  \
                                    .Ret<ffi::Buffer<D>>()  \
                                    .Ret<ffi::Buffer<D>>());

#define JCPS_ACTIVE(name, D)                                \
  XLA_FFI_DEFINE_HANDLER_SYMBOL(name, ActiveSweeps<D>,      \
                                ffi::Ffi::Bind()            \
                                    .Ctx<ffi::ThreadPool>() \
                                    .Arg<ffi::Buffer<D>>()  \
                                    .Arg<ffi::Buffer<D>>()  \
                                    .Arg<ffi::Buffer<D>>()  \
                                    .Arg<ffi::Buffer<D>>()  \
                                    .Arg<ffi::Buffer<D>>()  \
                                    .Arg<ffi::Buffer<D>>()  \
                                    .Arg<ffi::Buffer<D>>()  \
                                    .Attr<int64_t>("max_sweeps") \
                                    .Attr<int64_t>("active_size") \
                                    .Ret<ffi::Buffer<D>>());

JCPS_FULL(jcps_sor_full_sweep_f32, ffi::F32)
JCPS_FULL(jcps_sor_full_sweep_f64, ffi::F64)
JCPS_ACTIVE(jcps_sor_active_sweeps_f32, ffi::F32)
JCPS_ACTIVE(jcps_sor_active_sweeps_f64, ffi::F64)
