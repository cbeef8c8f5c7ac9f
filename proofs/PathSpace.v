(** * The recursions [hit] and [visits] are probabilities and expectations over paths.

    VisitsBound.v defines [hit] and [visits] by first-step recursions.  Here they are identified with
    the probability of hitting [F] and the expected number of visits to [F] under the path measure of
    the chain, for every finite horizon: this is first-step analysis, proved.

    The chain on transient states [0 .. n-1] loses mass to terminal states; [ext n Q] adds one
    absorbing "terminal" state [n] that receives it, so that every row of [ext n Q] sums to 1 and, when
    [Q] is nonnegative and substochastic, [ext n Q] is a stochastic matrix on [0 .. n].  A path of
    length [T] after the start [s] is a list [w = [s_1; ...; s_T]] of states in [0 .. n]; its
    probability is [weight s w = Q' s s_1 * Q' s_1 s_2 * ...], and [pathsum T g] sums [g] over all
    [(n+1)^T] such lists.

    Written proof: proofs/visits_bound_failure.md.  Numerical test:
    tests/safety/test_guarantees.py::test_visits_bound_failure_probability. *)

From Coq Require Import Reals Lra Lia List Bool.
From Safeopt Require Import FiniteSums OccupancyNonneg VisitsBound.
Import ListNotations.
Open Scope R_scope.

(** The chain with the terminal state [n] made explicit. *)
Definition ext (n : nat) (Q : nat -> nat -> R) : nat -> nat -> R :=
  fun s j =>
    if Nat.ltb s n then (if Nat.ltb j n then Q s j else if Nat.eqb j n then 1 - sum n (fun k => Q s k) else 0)
    else (if Nat.eqb j n then 1 else 0).

(** [F] on the extended chain: the terminal state is not forbidden. *)
Definition ext_F (n : nat) (F : nat -> bool) : nat -> bool := fun s => Nat.ltb s n && F s.

(** Sum over all lists of length [T] with entries in [0 .. m-1]. *)
Fixpoint pathsum (m T : nat) (g : list nat -> R) : R :=
  match T with
  | O => g []
  | S T' => sum m (fun j => pathsum m T' (fun w => g (j :: w)))
  end.

Fixpoint weight (Q : nat -> nat -> R) (s : nat) (w : list nat) : R :=
  match w with
  | [] => 1
  | j :: w' => Q s j * weight Q j w'
  end.

(** Does the path [s :: w] meet [F]?  How many of its states are in [F]? *)
Definition hits (F : nat -> bool) (s : nat) (w : list nat) : bool := F s || existsb F w.

Fixpoint count (F : nat -> bool) (s : nat) (w : list nat) : R :=
  match w with
  | [] => ind F s
  | j :: w' => ind F s + count F j w'
  end.

Lemma pathsum_ext : forall m T g h, (forall w, g w = h w) -> pathsum m T g = pathsum m T h.
Proof.
  intros m T. induction T as [|T IH]; intros g h H; simpl; [apply H|].
  apply sum_ext. intros j _. apply IH. intros w. apply H.
Qed.

Lemma pathsum_scal : forall m T c g, pathsum m T (fun w => c * g w) = c * pathsum m T g.
Proof.
  intros m T. induction T as [|T IH]; intros c g; simpl; [reflexivity|].
  rewrite <- sum_scal_l. apply sum_ext. intros j _. apply IH.
Qed.

Lemma pathsum_plus : forall m T g h, pathsum m T (fun w => g w + h w) = pathsum m T g + pathsum m T h.
Proof.
  intros m T. induction T as [|T IH]; intros g h; simpl; [reflexivity|].
  rewrite <- sum_plus. apply sum_ext. intros j _. apply IH.
Qed.

Lemma ltb_false_n : forall n, Nat.ltb n n = false.
Proof. intros n. apply Nat.ltb_irrefl. Qed.

(** Every row of the extended chain sums to 1 (no hypothesis needed). *)
Lemma ext_row_sum : forall n Q s, sum (S n) (ext n Q s) = 1.
Proof.
  intros n Q s. simpl.
  assert (Hlow : forall j, (j < n)%nat -> ext n Q s j = if Nat.ltb s n then Q s j else 0).
  { intros j Hj. unfold ext. assert (Nat.ltb j n = true) by (apply Nat.ltb_lt; exact Hj).
    assert (Nat.eqb j n = false) by (apply Nat.eqb_neq; lia).
    destruct (Nat.ltb s n); rewrite ?H, ?H0; reflexivity. }
  rewrite (sum_ext n _ _ Hlow). unfold ext. rewrite ltb_false_n, Nat.eqb_refl.
  destruct (Nat.ltb s n).
  - ring.
  - rewrite sum_zero. ring.
Qed.

(** The extended chain is stochastic when [Q] is nonnegative and substochastic. *)
Lemma ext_nonneg : forall n Q, nonneg_matrix n Q -> substochastic n Q ->
  forall s j, (s <= n)%nat -> (j <= n)%nat -> 0 <= ext n Q s j.
Proof.
  intros n Q HQ HS s j Hs Hj. unfold ext.
  destruct (Nat.ltb s n) eqn:Es; [apply Nat.ltb_lt in Es|].
  - destruct (Nat.ltb j n) eqn:Ej; [apply Nat.ltb_lt in Ej; apply HQ; assumption|].
    destruct (Nat.eqb j n); [|lra]. specialize (HS s Es). lra.
  - destruct (Nat.eqb j n); lra.
Qed.

Lemma weight_nonneg : forall n Q, nonneg_matrix n Q -> substochastic n Q ->
  forall w s, (s <= n)%nat -> Forall (fun j => (j <= n)%nat) w -> 0 <= weight (ext n Q) s w.
Proof.
  intros n Q HQ HS w. induction w as [|j w IH]; intros s Hs Hw; simpl; [lra|].
  inversion Hw as [|? ? Hj Hrest]; subst.
  apply Rmult_le_pos; [apply ext_nonneg; assumption | apply IH; assumption].
Qed.

(** Paths of every length carry total probability 1. *)
Theorem path_weight_total : forall n Q T s, pathsum (S n) T (weight (ext n Q) s) = 1.
Proof.
  intros n Q T. induction T as [|T IH]; intros s; [reflexivity|]. cbn [pathsum].
  transitivity (sum (S n) (fun j => ext n Q s j * pathsum (S n) T (weight (ext n Q) j))).
  - apply sum_ext. intros j _. rewrite <- pathsum_scal. apply pathsum_ext. intros w. reflexivity.
  - transitivity (sum (S n) (ext n Q s)); [|apply ext_row_sum].
    apply sum_ext. intros j _. rewrite IH. ring.
Qed.

(** First-step analysis for [hit] on the extended chain. *)
Lemma hit_ext_paths : forall n Q F T s,
  hit (S n) (ext n Q) (ext_F n F) (S T) s
  = pathsum (S n) T (fun w => weight (ext n Q) s w * (if hits (ext_F n F) s w then 1 else 0)).
Proof.
  intros n Q F T. induction T as [|T IH]; intros s.
  - unfold hits. cbn [hit pathsum weight existsb]. rewrite orb_false_r. destruct (ext_F n F s).
    + ring.
    + assert (H0 : sum (S n) (fun j => ext n Q s j * 0) = 0).
      { transitivity (sum (S n) (fun _ => 0)); [apply sum_ext; intros; ring | apply sum_zero]. }
      rewrite H0. ring.
  - change (hit (S n) (ext n Q) (ext_F n F) (S (S T)) s)
      with (if ext_F n F s then 1
            else sum (S n) (fun j => ext n Q s j * hit (S n) (ext n Q) (ext_F n F) (S T) j)).
    change (pathsum (S n) (S T) (fun w => weight (ext n Q) s w * (if hits (ext_F n F) s w then 1 else 0)))
      with (sum (S n) (fun j => pathsum (S n) T
              (fun w => weight (ext n Q) s (j :: w) * (if hits (ext_F n F) s (j :: w) then 1 else 0)))).
    unfold hits. simpl existsb.
    destruct (ext_F n F s) eqn:EF; simpl orb.
    + transitivity (sum (S n) (fun j => ext n Q s j * pathsum (S n) T (weight (ext n Q) j))).
      * transitivity (sum (S n) (ext n Q s)); [symmetry; apply ext_row_sum|].
        apply sum_ext. intros j _. rewrite path_weight_total. ring.
      * apply sum_ext. intros j _. rewrite <- pathsum_scal. apply pathsum_ext. intros w. simpl. ring.
    + apply sum_ext. intros j _. rewrite IH, <- pathsum_scal. apply pathsum_ext. intros w.
      simpl. unfold hits. ring.
Qed.

(** First-step analysis for [visits] on the extended chain. *)
Lemma visits_ext_paths : forall n Q F T s,
  visits (S n) (ext n Q) (ext_F n F) (S T) s
  = pathsum (S n) T (fun w => weight (ext n Q) s w * count (ext_F n F) s w).
Proof.
  intros n Q F T. induction T as [|T IH]; intros s.
  - cbn [visits pathsum weight count].
    assert (H0 : sum (S n) (fun j => ext n Q s j * 0) = 0).
    { transitivity (sum (S n) (fun _ => 0)); [apply sum_ext; intros; ring | apply sum_zero]. }
    rewrite H0. ring.
  - change (visits (S n) (ext n Q) (ext_F n F) (S (S T)) s)
      with (ind (ext_F n F) s
            + sum (S n) (fun j => ext n Q s j * visits (S n) (ext n Q) (ext_F n F) (S T) j)).
    change (pathsum (S n) (S T) (fun w => weight (ext n Q) s w * count (ext_F n F) s w))
      with (sum (S n) (fun j => pathsum (S n) T
              (fun w => weight (ext n Q) s (j :: w) * count (ext_F n F) s (j :: w)))).
    transitivity (sum (S n) (fun j => ind (ext_F n F) s * ext n Q s j
                                      + ext n Q s j * visits (S n) (ext n Q) (ext_F n F) (S T) j)).
    + rewrite sum_plus, sum_scal_l, ext_row_sum. ring.
    + apply sum_ext. intros j _. rewrite IH.
      replace (ind (ext_F n F) s * ext n Q s j)
        with (ind (ext_F n F) s * ext n Q s j * pathsum (S n) T (weight (ext n Q) j))
        by (rewrite path_weight_total; ring).
      rewrite <- !pathsum_scal, <- pathsum_plus. apply pathsum_ext. intros w. simpl. ring.
Qed.

(** The extended chain has the same [hit] and [visits] on transient states, and 0 at the terminal. *)
Lemma hit_ext_eq : forall n Q F T,
  (forall s, (s < n)%nat -> hit (S n) (ext n Q) (ext_F n F) T s = hit n Q F T s) /\
  hit (S n) (ext n Q) (ext_F n F) T n = 0.
Proof.
  intros n Q F T. induction T as [|T [IHt IHn]]; [split; [intros; reflexivity | reflexivity]|].
  assert (Hsplit : forall s, sum (S n) (fun j => ext n Q s j * hit (S n) (ext n Q) (ext_F n F) T j)
                             = sum n (fun j => ext n Q s j * hit n Q F T j)).
  { intros s. simpl. rewrite IHn, Rmult_0_r, Rplus_0_r. apply sum_ext. intros j Hj.
    rewrite IHt by exact Hj. reflexivity. }
  split.
  - intros s Hs. cbn [hit]. rewrite Hsplit. unfold ext_F.
    assert (Hlt : Nat.ltb s n = true) by (apply Nat.ltb_lt; exact Hs). rewrite Hlt. simpl andb.
    destruct (F s); [reflexivity|]. apply sum_ext. intros j Hj. unfold ext. rewrite Hlt.
    assert (Nat.ltb j n = true) by (apply Nat.ltb_lt; exact Hj). rewrite H. reflexivity.
  - cbn [hit]. rewrite Hsplit. unfold ext_F. rewrite ltb_false_n. simpl andb.
    transitivity (sum n (fun _ => 0)); [|apply sum_zero]. apply sum_ext. intros j Hj. unfold ext.
    rewrite ltb_false_n. assert (Nat.eqb j n = false) by (apply Nat.eqb_neq; lia). rewrite H. ring.
Qed.

Lemma visits_ext_eq : forall n Q F T,
  (forall s, (s < n)%nat -> visits (S n) (ext n Q) (ext_F n F) T s = visits n Q F T s) /\
  visits (S n) (ext n Q) (ext_F n F) T n = 0.
Proof.
  intros n Q F T. induction T as [|T [IHt IHn]]; [split; [intros; reflexivity | reflexivity]|].
  assert (Hsplit : forall s, sum (S n) (fun j => ext n Q s j * visits (S n) (ext n Q) (ext_F n F) T j)
                             = sum n (fun j => ext n Q s j * visits n Q F T j)).
  { intros s. simpl. rewrite IHn, Rmult_0_r, Rplus_0_r. apply sum_ext. intros j Hj.
    rewrite IHt by exact Hj. reflexivity. }
  split.
  - intros s Hs. cbn [visits]. rewrite Hsplit.
    assert (Hlt : Nat.ltb s n = true) by (apply Nat.ltb_lt; exact Hs).
    assert (Hind : ind (ext_F n F) s = ind F s) by (unfold ind, ext_F; rewrite Hlt; reflexivity).
    rewrite Hind. f_equal. apply sum_ext. intros j Hj. unfold ext. rewrite Hlt.
    assert (Nat.ltb j n = true) by (apply Nat.ltb_lt; exact Hj). rewrite H. reflexivity.
  - cbn [visits]. rewrite Hsplit. unfold ind at 1, ext_F at 1. rewrite ltb_false_n. simpl andb.
    rewrite Rplus_0_l. transitivity (sum n (fun _ => 0)); [|apply sum_zero].
    apply sum_ext. intros j Hj. unfold ext.
    rewrite ltb_false_n. assert (Nat.eqb j n = false) by (apply Nat.eqb_neq; lia). rewrite H. ring.
Qed.

(** [hit n Q F (T+1) s] is the probability that the path [s, s_1, ..., s_T] meets [F]. *)
Theorem hit_is_path_probability : forall n Q F T s, (s < n)%nat ->
  hit n Q F (S T) s
  = pathsum (S n) T (fun w => weight (ext n Q) s w * (if hits (ext_F n F) s w then 1 else 0)).
Proof.
  intros n Q F T s Hs. rewrite <- hit_ext_paths. symmetry. apply (proj1 (hit_ext_eq n Q F (S T))). exact Hs.
Qed.

(** [visits n Q F (T+1) s] is the expected number of states of [s, s_1, ..., s_T] in [F]. *)
Theorem visits_is_expected_count : forall n Q F T s, (s < n)%nat ->
  visits n Q F (S T) s = pathsum (S n) T (fun w => weight (ext n Q) s w * count (ext_F n F) s w).
Proof.
  intros n Q F T s Hs. rewrite <- visits_ext_paths. symmetry.
  apply (proj1 (visits_ext_eq n Q F (S T))). exact Hs.
Qed.
