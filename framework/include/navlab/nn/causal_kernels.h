// The small products of causal self-attention, one (sequence, head) block at
// a time: L x L scores against [L, dh] rows, on the causal part (j <= i)
// only. At L = 45, dh = 16 a GEMM library spends more time packing these
// blocks than multiplying them, and a dense product does twice the work.
//
// The kernels are written on Eigen's packet primitives (one SIMD register:
// 16 floats on AVX-512, 8 doubles, narrower on older CPUs) with explicit
// fused multiply-adds, so the build's -ffp-contract=off does not split
// them, and with several independent accumulators (kRows), so that they
// run at the FMA units' throughput rather than their latency.
//
// Layout: [L, dh] operands are raw row-major pointers with a row stride.
// L x L blocks (scores, probabilities, their gradients) have rows padded to
// Padded(L), a whole number of packets, and are exactly zero above the
// diagonal and in the padding; every kernel keeps that so, and relies on it
// instead of testing j <= i.
#ifndef NAVLAB_NN_CAUSAL_KERNELS_H_
#define NAVLAB_NN_CAUSAL_KERNELS_H_

#include <algorithm>
#include <cmath>
#include <utility>

#include <Eigen/Core>

namespace navlab::nn::internal {

template <typename T>
struct CausalKernels {
  using Index = Eigen::Index;
  using Packet = typename Eigen::internal::packet_traits<T>::type;
  static constexpr Index kLane = Eigen::internal::unpacket_traits<Packet>::size;
  // Rows computed together: independent accumulators that hide the FMA
  // latency. Loops over them have this fixed trip count, so that the
  // compiler keeps the accumulators in registers; rows past the end of a
  // block repeat its last row and their results are dropped.
  static constexpr Index kRows = 8;

  // Row length of an L x L block: a whole number of packets and of kRows
  // (both powers of two), so that a block of kRows columns never crosses
  // a row's end.
  static constexpr Index kPad = kLane > kRows ? kLane : kRows;
  static Index Padded(Index L) { return (L + kPad - 1) / kPad * kPad; }

  // Lanes j0 .. j0 + kLane - 1 that lie at or left of the diagonal of row i
  // (all ones bits), the others zero.
  static Packet CausalMask(Index i, Index j0) {
    using namespace Eigen::internal;
    return pcmp_le(plset<Packet>(static_cast<T>(j0)), pset1<Packet>(static_cast<T>(i)));
  }

  // s[i, j] = (a_i . c_j) * scale for j <= i, else 0; s: [L, Padded(L)].
  // a, c: [L, dh] with row strides. ct: scratch of dh * Padded(L).
  static void Scores(Index L, Index dh, const T* a, Index a_stride, const T* c,
                     Index c_stride, T scale, T* ct, T* s) {
    using namespace Eigen::internal;
    const Index lp = Padded(L);
    Transpose(L, dh, c, c_stride, ct);
    const Packet vscale = pset1<Packet>(scale);
    const Packet zero = pset1<Packet>(T(0));
    for (Index i0 = 0; i0 < L; i0 += kRows) {
      const Index rows = std::min(kRows, L - i0);
      const T* ar[kRows];
      for (Index r = 0; r < kRows; ++r) ar[r] = a + std::min(i0 + r, L - 1) * a_stride;
      for (Index j0 = 0; j0 < lp; j0 += kLane) {
        if (j0 > i0 + rows - 1) {  // right of every row's diagonal
          for (Index r = 0; r < rows; ++r) pstoreu(s + (i0 + r) * lp + j0, zero);
          continue;
        }
        Packet acc[kRows];
        for (Index r = 0; r < kRows; ++r) acc[r] = zero;
        for (Index x = 0; x < dh; ++x) {
          const Packet cv = ploadu<Packet>(ct + x * lp + j0);
          for (Index r = 0; r < kRows; ++r) {
            acc[r] = pmadd(pset1<Packet>(ar[r][x]), cv, acc[r]);
          }
        }
        // a fixed trip count here too: with `rows` as the bound, acc[] would
        // be indexed by a variable and live in memory, stored at every FMA
        for (Index r = 0; r < kRows; ++r) {
          const Index i = i0 + r;
          if (r < rows) pstoreu(s + i * lp + j0, pand(pmul(acc[r], vscale), CausalMask(i, j0)));
        }
      }
    }
  }

  // ct[x * Padded(L) + j] = c[j * c_stride + x]: the [L, dh] rows of c as
  // dh rows of Padded(L). Columns j >= L hold finite values (copies of row
  // L - 1 or zeros) that the causal masks discard. Whole kLane x kLane
  // blocks are transposed in registers when dh is a multiple of kLane.
  static void Transpose(Index L, Index dh, const T* c, Index c_stride, T* ct) {
    using namespace Eigen::internal;
    const Index lp = Padded(L);
    if (dh % kLane != 0) {
      for (Index x = 0; x < dh; ++x) {
        T* ctx = ct + x * lp;
        for (Index j = 0; j < L; ++j) ctx[j] = c[j * c_stride + x];
        for (Index j = L; j < lp; ++j) ctx[j] = T(0);
      }
      return;
    }
// PacketBlock<Packet, n> drops the packet type's vector attributes as a
// template argument, which is what Eigen intends; GCC warns about it.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wignored-attributes"
#endif
    for (Index j0 = 0; j0 < lp; j0 += kLane) {
      for (Index x0 = 0; x0 < dh; x0 += kLane) {
        PacketBlock<Packet, kLane> block;
        for (Index r = 0; r < kLane; ++r) {
          block.packet[r] = ploadu<Packet>(c + std::min(j0 + r, L - 1) * c_stride + x0);
        }
        ptranspose(block);
        for (Index r = 0; r < kLane; ++r) pstoreu(ct + (x0 + r) * lp + j0, block.packet[r]);
      }
    }
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic pop
#endif
  }

  // Softmax of each row's causal part, in place; s: [L, Padded(L)] as Scores
  // leaves it. Zeros stay zero. Rows go kGroup at a time with independent
  // reductions, so that one row's max, exp, sum and division overlap the
  // next rows' instead of waiting for each other; the rest one by one.
  static void Softmax(Index L, T* s) {
    using namespace Eigen::internal;
    const Index lp = Padded(L);
    const Packet lowest = pset1<Packet>(Eigen::NumTraits<T>::lowest());
    constexpr Index kGroup = 4;
    Index i0 = 0;
    for (; i0 + kGroup <= L; i0 += kGroup) {
      const Index end = i0 + kGroup;  // lanes 0..i0+kGroup-1 cover every row's causal part
      Packet vmax[kGroup], vsum[kGroup], m[kGroup];
      for (Index g = 0; g < kGroup; ++g) vmax[g] = lowest;
      for (Index j0 = 0; j0 < end; j0 += kLane) {
        for (Index g = 0; g < kGroup; ++g) {
          vmax[g] = pmax(vmax[g], pselect(CausalMask(i0 + g, j0),
                                          ploadu<Packet>(s + (i0 + g) * lp + j0), lowest));
        }
      }
      for (Index g = 0; g < kGroup; ++g) {
        m[g] = pset1<Packet>(predux_max(vmax[g]));
        vsum[g] = pset1<Packet>(T(0));
      }
      for (Index j0 = 0; j0 < end; j0 += kLane) {
        for (Index g = 0; g < kGroup; ++g) {
          T* row = s + (i0 + g) * lp;
          const Packet e = pand(pexp(psub(ploadu<Packet>(row + j0), m[g])), CausalMask(i0 + g, j0));
          pstoreu(row + j0, e);
          vsum[g] = padd(vsum[g], e);
        }
      }
      for (Index g = 0; g < kGroup; ++g) m[g] = pset1<Packet>(T(1) / predux(vsum[g]));
      for (Index j0 = 0; j0 < end; j0 += kLane) {
        for (Index g = 0; g < kGroup; ++g) {
          T* row = s + (i0 + g) * lp;
          pstoreu(row + j0, pmul(ploadu<Packet>(row + j0), m[g]));
        }
      }
    }
    for (Index i = i0; i < L; ++i) {
      T* row = s + i * lp;
      const Index end = i + 1;  // lanes 0..i
      Packet vmax = lowest;
      for (Index j0 = 0; j0 < end; j0 += kLane) {
        vmax = pmax(vmax, pselect(CausalMask(i, j0), ploadu<Packet>(row + j0), lowest));
      }
      const Packet m = pset1<Packet>(predux_max(vmax));
      Packet vsum = pset1<Packet>(T(0));
      for (Index j0 = 0; j0 < end; j0 += kLane) {
        const Packet e = pand(pexp(psub(ploadu<Packet>(row + j0), m)), CausalMask(i, j0));
        pstoreu(row + j0, e);
        vsum = padd(vsum, e);
      }
      const Packet inv = pset1<Packet>(T(1) / predux(vsum));
      for (Index j0 = 0; j0 < end; j0 += kLane) {
        pstoreu(row + j0, pmul(ploadu<Packet>(row + j0), inv));
      }
    }
  }

  // Through the softmax: ds_i = p_i * (dp_i - dp_i . p_i) * scale, in place
  // of dp; with a dropout mask, dp is first multiplied by it. All
  // [L, Padded(L)]; p's zeros keep ds zero above the diagonal.
  static void SoftmaxBackward(Index L, const T* p, const T* mask, T scale, T* dp) {
    using namespace Eigen::internal;
    const Index lp = Padded(L);
    const Packet vscale = pset1<Packet>(scale);
    for (Index i = 0; i < L; ++i) {
      T* d = dp + i * lp;
      const T* pr = p + i * lp;
      const Index end = Padded(i + 1);
      Packet vdot = pset1<Packet>(T(0));
      for (Index j0 = 0; j0 < end; j0 += kLane) {
        Packet g = ploadu<Packet>(d + j0);
        if (mask != nullptr) {
          g = pmul(g, ploadu<Packet>(mask + i * lp + j0));
          pstoreu(d + j0, g);
        }
        vdot = pmadd(g, ploadu<Packet>(pr + j0), vdot);
      }
      const Packet dot = pset1<Packet>(predux(vdot));
      for (Index j0 = 0; j0 < end; j0 += kLane) {
        const Packet g = ploadu<Packet>(d + j0);
        pstoreu(d + j0, pmul(pmul(ploadu<Packet>(pr + j0), psub(g, dot)), vscale));
      }
    }
  }

  // out = w r (transposed = false: out_i = sum_j w_ij r_j) or
  // out = w^T r (transposed = true: out_j = sum_i w_ij r_i); w: [L, Padded(L)],
  // r, out: [L, dh] with row strides. Overwrites out.
  static void Combine(Index L, Index dh, const T* w, const T* r, Index r_stride, T* out,
                      Index out_stride, bool transposed) {
    const Index lp = Padded(L);
    if (dh % kLane != 0) {
      CombineAnyWidth(L, dh, w, r, r_stride, out, out_stride, transposed);
      return;
    }
    if (!transposed && L >= kRows &&
        CombineStripsFor(std::make_index_sequence<kStripWidths>(), L, dh, w, r, r_stride, out,
                         out_stride)) {
      return;
    }
    using namespace Eigen::internal;
    for (Index i0 = 0; i0 < L; i0 += kRows) {
      const Index rows = std::min(kRows, L - i0);
      for (Index x0 = 0; x0 < dh; x0 += kLane) {
        Packet acc[kRows];
        for (Index q = 0; q < kRows; ++q) acc[q] = pset1<Packet>(T(0));
        if (!transposed) {
          // rows i0.. of w: nonzero up to column i0 + rows - 1
          const T* wq[kRows];
          for (Index q = 0; q < kRows; ++q) wq[q] = w + std::min(i0 + q, L - 1) * lp;
          const Index end = i0 + rows;
          for (Index j = 0; j < end; ++j) {
            const Packet rv = ploadu<Packet>(r + j * r_stride + x0);
            for (Index q = 0; q < kRows; ++q) {
              acc[q] = pmadd(pset1<Packet>(wq[q][j]), rv, acc[q]);
            }
          }
        } else {
          // columns i0.. of w: nonzero from row i0 down (columns past L - 1
          // are padding zeros)
          for (Index j = i0; j < L; ++j) {
            const Packet rv = ploadu<Packet>(r + j * r_stride + x0);
            const T* wj = w + j * lp + i0;
            for (Index q = 0; q < kRows; ++q) {
              acc[q] = pmadd(pset1<Packet>(wj[q]), rv, acc[q]);
            }
          }
        }
        for (Index q = 0; q < kRows; ++q) {  // fixed trip count, as in Scores
          if (q < rows) pstoreu(out + (i0 + q) * out_stride + x0, acc[q]);
        }
      }
    }
  }

  // Combine's out = w r with a row length of w known at compile time, for
  // L >= kRows. The kRows rows of a strip are then one pointer with constant
  // offsets; with a run-time row length the compiler keeps kRows pointers,
  // more general registers than the loop has left, and moves two of them
  // in and out of vector registers at every step. The last strip, when
  // short, is moved up to end at row L - 1 so that all its rows exist; its
  // first rows, stored by the strip before, are not stored again. Each row
  // sums the same terms in the same order as in Combine's general loop.
  static constexpr Index kStripWidths = 8;  // row lengths kPad, 2 kPad, ..., 8 kPad

  template <Index kLp>
  static void CombineStrips(Index L, Index dh, const T* w, const T* r, Index r_stride, T* out,
                            Index out_stride) {
    using namespace Eigen::internal;
    for (Index i0 = 0; i0 < L; i0 += kRows) {
      const Index s0 = std::min(i0, L - kRows);
      const T* w0 = w + s0 * kLp;
      const Index end = s0 + kRows;  // rows s0.. are nonzero up to column end - 1
      for (Index x0 = 0; x0 < dh; x0 += kLane) {
        Packet acc[kRows];
        for (Index q = 0; q < kRows; ++q) acc[q] = pset1<Packet>(T(0));
        for (Index j = 0; j < end; ++j) {
          const Packet rv = ploadu<Packet>(r + j * r_stride + x0);
          for (Index q = 0; q < kRows; ++q) {
            acc[q] = pmadd(pset1<Packet>(w0[q * kLp + j]), rv, acc[q]);
          }
        }
        for (Index q = 0; q < kRows; ++q) {
          if (s0 + q >= i0) pstoreu(out + (s0 + q) * out_stride + x0, acc[q]);
        }
      }
    }
  }

  // Runs CombineStrips<(k + 1) kPad> for the k with Padded(L) = (k + 1) kPad;
  // false if there is none.
  template <std::size_t... k>
  static bool CombineStripsFor(std::index_sequence<k...>, Index L, Index dh, const T* w,
                               const T* r, Index r_stride, T* out, Index out_stride) {
    const Index lp = Padded(L);
    return ((lp == kPad * static_cast<Index>(k + 1)
                 ? (CombineStrips<kPad * static_cast<Index>(k + 1)>(L, dh, w, r, r_stride, out,
                                                                     out_stride),
                    true)
                 : false) ||
            ...);
  }

  // Combine for head widths that are not a multiple of the packet size.
  static void CombineAnyWidth(Index L, Index dh, const T* w, const T* r, Index r_stride,
                              T* out, Index out_stride, bool transposed) {
    const Index lp = Padded(L);
    for (Index i = 0; i < L; ++i) {
      T* o = out + i * out_stride;
      std::fill(o, o + dh, T(0));
      if (!transposed) {
        for (Index j = 0; j <= i; ++j) {
          for (Index x = 0; x < dh; ++x) o[x] += w[i * lp + j] * r[j * r_stride + x];
        }
      } else {
        for (Index j = i; j < L; ++j) {
          for (Index x = 0; x < dh; ++x) o[x] += w[j * lp + i] * r[j * r_stride + x];
        }
      }
    }
  }
};

}  // namespace navlab::nn::internal

#endif  // NAVLAB_NN_CAUSAL_KERNELS_H_
