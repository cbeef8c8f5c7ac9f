(** * Theorem 3c: the LPAL guarantee (thesis eq. 3.24, Syed and Schapire).

    [v_L i] is feature [i]'s expected value (eq. 3.23, in the occupancy's scaling) under the LPAL
    occupancy, [v_E i] under the expert's, [v_hat i] its empirical estimate, for [i < k].  LPAL maximises
    the margin [beta] subject to [beta <= v_L i - v_hat i] for every feature.  For a reward that is a
    convex combination [R = sum_i w_i phi_i] ([w >= 0], [sum w = 1]) the value is [w . v].

    If every estimate is within [eps] ([|v_E i - v_hat i| <= eps]), the expert's occupancy is feasible with
    margin [-eps], so the optimal margin is [>= -eps], and for every such [w]
    [w . v_L >= w . v_E + beta - eps >= w . v_E - 2 eps].

    Written proof: proofs/lpal_margin.md.  Numerical test:
    tests/imitation/test_bounds.py::test_lpal_feature_margin. *)

From Coq Require Import Reals Lra Lia.
From Safeopt Require Import FiniteSums.
Open Scope R_scope.

Definition in_simplex (k : nat) (w : nat -> R) : Prop :=
  (forall i, (i < k)%nat -> 0 <= w i) /\ sum k w = 1.

(** A convex combination is at least the smallest entry. *)
Lemma simplex_dot_ge : forall k w (a : nat -> R) (m : R),
  in_simplex k w -> (forall i, (i < k)%nat -> m <= a i) -> m <= dot k w a.
Proof.
  intros k w a m [Hw Hs] Ha. replace m with (sum k (fun i => w i * m)).
  - unfold dot. apply sum_le. intros i Hi. apply Rmult_le_compat_l; [apply Hw | apply Ha]; exact Hi.
  - rewrite sum_scal_r, Hs. ring.
Qed.

(** The margin holds for every convex combination of the features. *)
Theorem lpal_margin : forall k (w v_L v_hat : nat -> R) (beta : R),
  in_simplex k w -> (forall i, (i < k)%nat -> beta <= v_L i - v_hat i) ->
  dot k w v_L - dot k w v_hat >= beta.
Proof.
  intros k w v_L v_hat beta Hw Hb. apply Rle_ge. rewrite <- dot_sub_r.
  apply simplex_dot_ge; [exact Hw|]. intros i Hi. unfold vsub. apply Hb. exact Hi.
Qed.

(** LPAL's guarantee against the expert, with estimation error [eps] in every feature. *)
Theorem lpal_margin_bound : forall k (w v_L v_E v_hat : nat -> R) (beta eps : R),
  in_simplex k w ->
  (forall i, (i < k)%nat -> beta <= v_L i - v_hat i) ->
  (forall beta', (forall i, (i < k)%nat -> beta' <= v_E i - v_hat i) -> beta' <= beta) ->
  (forall i, (i < k)%nat -> Rabs (v_E i - v_hat i) <= eps) ->
  dot k w v_L >= dot k w v_E + beta - eps /\ dot k w v_L >= dot k w v_E - 2 * eps.
Proof.
  intros k w v_L v_E v_hat beta eps Hw Hb Hopt Heps.
  assert (H1 := lpal_margin k w v_L v_hat beta Hw Hb).
  assert (Hentry : forall i, (i < k)%nat -> - eps <= v_E i - v_hat i <= eps).
  { intros i Hi. specialize (Heps i Hi). revert Heps. unfold Rabs.
    destruct (Rcase_abs (v_E i - v_hat i)); intros; lra. }
  assert (Hest : dot k w v_E - dot k w v_hat <= eps).
  { rewrite <- dot_sub_r. destruct Hw as [Hw Hs]. rewrite <- (Rmult_1_l eps), <- Hs, <- sum_scal_r.
    unfold dot. apply sum_le. intros i Hi. unfold vsub.
    apply Rmult_le_compat_l; [apply Hw; exact Hi|]. specialize (Hentry i Hi). lra. }
  assert (Hbeta : - eps <= beta).
  { apply Hopt. intros i Hi. specialize (Hentry i Hi). lra. }
  split; lra.
Qed.
